"""Decision latency of online session adaptation against a 256x256 complex fft2, on one thread.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/adapt_latency.py --model REAL.wvm --data PATH/mhomeges \
        [--users 813,816] [--distances 2.55,3] [--record]

The recordings are cut into segments by serve's segmenter (``--segment mhomeges``) first; then each
segment's decision (``Recogniser.decide``: features, session statistics, model, rejection) is
timed, without and with ``--adapt online`` (the AdaBN updates on their worker thread, as serve runs
them). The reference, numpy's ``fft2`` of a 256x256 complex128 array, is timed in the same run
before and after (median of 200 calls each). Target: the median adapted decision within 1.25x of it.
The plain path is also timed with the adapter's work (an AdaBN copy compiled for onnxruntime) done
between its decisions, untimed: what that work costs the next decision through cold caches. The
adapted path is also timed while a second thread fine-tunes a copy of the model without pause, as
the adapter's self-training does for a few seconds every 64 segments (its own self-training off).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from _record import record  # noqa: E402


def fft2_ms(n: int = 200) -> float:
    x = (np.random.default_rng(0).standard_normal((256, 256))
         + 1j * np.random.default_rng(1).standard_normal((256, 256)))
    t = []
    for _ in range(n):
        t0 = time.perf_counter()
        np.fft.fft2(x)
        t.append(time.perf_counter() - t0)
    return statistics.median(t) * 1e3


def quantile(v, q):
    return float(np.quantile(np.asarray(v), q)) if v else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--users", default="813,816")
    ap.add_argument("--distances", default="2.55,3")
    ap.add_argument("--record", action="store_true", help="write the section of docs/benchmarks.md")
    args = ap.parse_args()

    import torch

    from waveman.evaluate.recording_streams import SEGMENT_PRESET, select
    from waveman.io.sources import open_source
    from waveman.pipeline import load_pipeline
    import threading

    from waveman.runtime.adapt import AdaptConfig, OnlineAdapter
    from waveman.runtime.segment import GestureSegmenter, SegmentConfig
    from waveman.runtime.serve import DecisionConfig, Recogniser
    from waveman.train.adapt import fine_tune, session_batchnorm

    torch.set_num_threads(1)
    recs, _ = select(Path(args.data), [float(d) for d in args.distances.split(",")], args.users.split(","))
    cfg = SegmentConfig.preset(SEGMENT_PRESET)
    segments = []
    for rec in recs:
        with open_source(f"mhomeges:{rec.path}", realtime=False) as src:
            seg = GestureSegmenter(cfg, src.frame_period_s)
            for frame, _ in src.frames_with_truth():
                segments.extend(s for s in seg.push(frame) if s.reason != "too_long")
            segments.extend(s for s in seg.flush() if s.reason != "too_long")
    pipe = load_pipeline(args.model, threads=1, backend="onnx")
    ref0 = fft2_ms()
    timings = {}
    busy = np.zeros((16, *pipe.spec.shape), np.float32)
    prior = pipe.session_prior
    stop = threading.Event()

    def self_training() -> None:  # fine-tuning without pause, as the adapter's worker does while it self-trains
        x = np.asarray(prior["anchor_inputs"], np.float32)
        while not stop.is_set():
            fine_tune(pipe.model, x, prior["anchor_labels"], lr=5e-4, epochs=1)

    for name in ("none", "none-busy", "online", "online-training"):
        if name == "online-training" and prior.get("anchor_inputs") is None:
            continue  # a bundle without anchors does not self-train
        adapter = None
        if name.startswith("online"):
            adapter = OnlineAdapter(pipe, AdaptConfig(self_train_every=0) if name == "online-training" else None)
        trainer = threading.Thread(target=self_training, daemon=True) if name == "online-training" else None
        if trainer is not None:
            trainer.start()
        rec = Recogniser(pipe, 0.1, cfg, DecisionConfig(), adapter)
        t = []
        for s in segments:
            t0 = time.perf_counter()
            rec.decide(s)
            t.append((time.perf_counter() - t0) * 1e3)
            if adapter is not None:
                adapter.wait()  # a segment a second leaves the update its time; it is not on the path timed
            elif name == "none-busy":  # the same work between decisions as the adapter's, untimed
                pipe.compile(session_batchnorm(pipe.model, busy, 10.0))
        timings[name] = t
        if trainer is not None:
            stop.set()
            trainer.join()
        if adapter is not None:
            adapter.close()
    ref = (ref0 + fft2_ms()) / 2
    rows = ["| decision path | median | p90 | p99 | median / fft2 |", "|---|---|---|---|---|",
            f"| reference: numpy fft2, 256x256 complex128 | {ref:.3f} ms | | | 1.00 |"]
    for name, label in (("none", "plain (`waveman serve`)"),
                        ("none-busy", "plain, after the adapter's work between decisions (cold caches)"),
                        ("online", "`--adapt online`"),
                        ("online-training", "`--adapt online`, while the worker self-trains")):
        if name not in timings:
            continue
        t = timings[name]
        rows.append(f"| {label} | {quantile(t, .5):.3f} ms | {quantile(t, .9):.3f} ms | {quantile(t, .99):.3f} ms "
                    f"| {quantile(t, .5) / ref:.2f} |")
    body = (f"{len(segments)} segments of {len(recs)} recordings (participants {args.users}, distances "
            f"{args.distances} m), model `{Path(args.model).name}` ({pipe!r}), one thread. A decision: features "
            "(alignment, spectrograms), the session's statistics, the model, rejection; AdaBN and self-training run "
            "after it on the adapter's worker thread.\n\n" + "\n".join(rows) + "\n\nTarget: the adapted median within 1.25x of "
            f"the fft2: {'met' if quantile(timings['online'], .5) <= 1.25 * ref else 'not met'}.")
    if args.record:
        record("adapt-latency", "Online runtime: decision latency with session adaptation",
               "OMP_NUM_THREADS=1 python benchmarks/adapt_latency.py --model REAL.wvm --data PATH/mhomeges --record",
               body)
    else:
        print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
