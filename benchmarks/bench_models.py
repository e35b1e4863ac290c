"""Models benchmark: inference latency of the full pipeline (torch vs onnxruntime), file sizes,
and training throughput of GestureNet and the enhancer on 2 CPU threads.

    .venv/bin/python benchmarks/bench_models.py [--data data/tiny.h5] [--samples 6000]

Latency: batch 1, one thread, per instance: alignment + spectrograms (numpy) + enhancer +
classifier. Instances come from ``--data`` (default data/tiny.h5, else simulated on the fly).
The weights do not change the cost, so the pipeline is built untrained with the shipped sizes.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _record import record  # noqa: E402

from waveman.models import create  # noqa: E402
from waveman.models.enhancer import CycleGAN, Enhancer  # noqa: E402
from waveman.pipeline import Pipeline  # noqa: E402
from waveman.features.featurize import extract_features, featurize  # noqa: E402
from waveman.features.spec import FeatureSpec  # noqa: E402
from waveman.methods import method  # noqa: E402
from waveman.train.config import TrainConfig  # noqa: E402
from waveman.train.fit import fit  # noqa: E402
from waveman.train.predict import decide  # noqa: E402
from waveman.train.enhancer import EnhancerConfig  # noqa: E402


def instances(path: str | None, n: int):
    if path and Path(path).exists():
        from waveman.io.dataset import open_dataset

        ds = open_dataset(path)
        idx = np.linspace(0, len(ds) - 1, min(n, len(ds))).astype(int)
        return [ds[int(i)].frames for i in idx], path
    from waveman.scene.simulate import simulate_sample

    return [simulate_sample("wave", distance_m=1.5 + 0.3 * (i % 8), azimuth_deg=5.0 * (i % 5), seed=i).frames
            for i in range(n)], "simulated (waveman.scene.simulate_sample)"


def build_pipeline(backend: str, onnx_path=None) -> Pipeline:
    spec = method("ours").spec()
    c = EnhancerConfig()
    torch.manual_seed(0)
    mkw = {"num_classes": 6, "in_channels": spec.shape[0], "input_size": spec.shape[1:], "attention": "dbca"}
    model = create("gesturenet", **mkw)
    enh = Enhancer(spec.shape[0], **c.generator_kwargs())
    with torch.no_grad():  # a non-identity enhancer, so ONNX cannot fold it away
        for p in enh.parameters():
            p.add_(0.01 * torch.randn_like(p))
    return Pipeline(spec, model, ["wave", "beckon", "push", "swipe_left", "swipe_right", "none"], enh,
                    model_kwargs=mkw, enhancer_kwargs=c.generator_kwargs(), backend=backend, num_threads=1,
                    onnx_path=onnx_path)


def latency(pipe: Pipeline, data, repeats: int = 3) -> dict[str, float]:
    spec = pipe.spec
    feats, model, total = [], [], []
    for _ in range(repeats):
        for frames in data:
            t0 = time.perf_counter()
            f = featurize(frames, spec)
            t1 = time.perf_counter()
            if f.usable:
                pipe.probabilities(f.x[None])
            t2 = time.perf_counter()
            feats.append(t1 - t0)
            model.append(t2 - t1)
            total.append(t2 - t0)
    ms = lambda v: 1e3 * statistics.median(v)  # noqa: E731
    p90 = lambda v: 1e3 * float(np.percentile(v, 90))  # noqa: E731
    return {"features": ms(feats), "model": ms(model), "total": ms(total), "total_p90": p90(total)}


def train_throughput(n: int, threads: int) -> dict[str, float]:
    torch.set_num_threads(threads)
    out = {}
    g = torch.Generator().manual_seed(0)
    for name, kw in (("GestureNet+DBCA 3x32x32 (16/32/64)", {"attention": "dbca"}),
                     ("GestureNet, no attention", {"attention": "none"}),
                     ("GestureNet+DBCA large 3x32x32 (32/64/128, fc 128)", {"attention": "dbca", "widths": (32, 64, 128),
                                                                           "hidden": 128})):
        m = create("gesturenet", num_classes=5, **kw)
        x = torch.rand(n, 3, 32, 32, generator=g)
        y = torch.randint(0, 5, (n,), generator=g)
        opt = torch.optim.Adam(m.parameters(), 1e-3)
        m.train()
        t0, c0 = time.perf_counter(), time.process_time()
        perm = torch.randperm(n, generator=g)
        for i in range(0, n, 64):
            b = perm[i:i + 64]
            loss = torch.nn.functional.cross_entropy(m(x[b]), y[b])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        out[name] = (n / (time.perf_counter() - t0), n / (time.process_time() - c0))
    for name in ("ts-drspa", "shufflenet-traj", "5d-dcn", "di-gesture"):
        m = create(name, num_classes=5)
        x = m.example_input(64 * 20)
        y = torch.randint(0, 5, (len(x),), generator=g)
        opt = torch.optim.Adam(m.parameters(), 1e-3)
        t0, c0 = time.perf_counter(), time.process_time()
        for i in range(0, len(x), 64):
            loss = torch.nn.functional.cross_entropy(m(x[i:i + 64]), y[i:i + 64])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        out[name] = (len(x) / (time.perf_counter() - t0), len(x) / (time.process_time() - c0))
    c = EnhancerConfig()
    gan = CycleGAN(3, ngf=c.ngf, n_blocks=c.n_blocks, ndf=c.ndf, pool_size=c.pool_size)
    s = torch.rand(c.batch_size, 3, 32, 32, generator=g)
    its = 30
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(its):
        gan.set_input(s, s.flip(0))
        gan.optimize_parameters()
    out["enhancer (CycleGAN iteration, per sample)"] = (its * c.batch_size / (time.perf_counter() - t0),
                                                        its * c.batch_size / (time.process_time() - c0))
    return out


def _split(fs, train_positions=("P1", "P3", "P5")):
    pos = np.asarray([str(v) for v in fs.meta["position"]])
    tr = np.flatnonzero(np.isin(pos, train_positions))
    te = np.flatnonzero(~np.isin(pos, train_positions) & (pos != "free"))
    return tr, te


def reject_study(data: str, epochs: int, threads: int) -> str:
    """Reject motions as an extra class vs a confidence threshold, on the P1,P3,P5 split."""

    fs = extract_features(data, method("ours").spec())
    tr, te = _split(fs)
    rows = ["| reject handling | threshold | gesture accuracy (unseen P2,P4,P6) | reject rate (unseen) |", "|---|---|---|---|"]
    for rc in (True, False):
        cfg = TrainConfig.for_method("ours", epochs=epochs, enhance=False, reject_class=rc)
        r = fit(fs, tr, method="ours", test_idx=te, train_config=cfg, num_threads=threads)
        p = r.predictions
        rej = p["true"] == "none"
        for thr in (0.0, 0.5, 0.7, 0.9):
            pred = decide(p["prob"], p["usable"], r.classes, thr)
            rows.append(f"| {'extra class' if rc else 'threshold only'} | {thr:.1f} | "
                        f"{np.mean(pred[~rej] == p['true'][~rej]):.3f} | {np.mean(pred[rej] == 'none'):.3f} |")
    n_rej = int((fs.labels[tr] == "none").sum())
    return (f"Data: {data} (sha256 {fs.source['sha256'][:12]}), train P1,P3,P5 ({len(tr)} samples, {n_rej} reject), "
            f"test P2,P4,P6 ({len(te)}), {epochs} epochs, alignment, DBCA, no enhancer, seed 0.\n\n" + "\n".join(rows))


def size_study(data: str, epochs: int, threads: int, rows_n: int = 3) -> str:
    """What the CPU-sized GestureNet costs in accuracy against a wider one (and a 64-bin input)."""

    rows = ["| model | input | params | train samples/s | unseen accuracy (P2,P4,P6) | seen accuracy (P1,P3,P5 held-out reps) |",
            "|---|---|---|---|---|---|"]
    base = method("ours").spec()
    big_in = FeatureSpec(features=base.features.replace(bins=64, time_steps=64), align=base.align)
    for label, spec, kw in (("GestureNet 16/32/64, fc 64 (shipped)", base, {}),
                            ("GestureNet 32/64/128, fc 128", base, {"widths": [32, 64, 128], "hidden": 128}),
                            ("GestureNet 16/32/64, fc 64", big_in, {}))[:rows_n]:
        fs = extract_features(data, spec, cache_dir=Path(data).parent.parent / "runs" / ".features")
        tr, te = _split(fs)
        rep = np.asarray(fs.meta.get("repetition", np.zeros(len(fs))))
        hold = tr[rep[tr] % 5 == 4]
        fit_idx = np.setdiff1d(tr, hold)
        cfg = TrainConfig.for_method("ours", epochs=epochs, enhance=False, model_kwargs=kw)
        r = fit(fs, fit_idx, method="ours", test_idx=np.concatenate([te, hold]), train_config=cfg, num_threads=threads)
        p = r.predictions
        g = p["true"] != "none"
        unseen = np.isin(p["index"], te) & g
        seen = np.isin(p["index"], hold) & g
        n = sum(q.numel() for q in r.model.parameters())
        rows.append(f"| {label} | {spec.shape} | {n:,} | {r.metrics['train_samples_per_s']:.0f} | "
                    f"{np.mean(p['pred'][unseen] == p['true'][unseen]):.3f} | {np.mean(p['pred'][seen] == p['true'][seen]):.3f} |")
        print(rows[-1], flush=True)
    return (f"Data: {data}, train P1,P3,P5 minus every 5th repetition, {epochs} epochs, alignment + DBCA, no "
            f"enhancer, seed 0, {threads} thread(s).\n\n" + "\n".join(rows))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="data/tiny.h5")
    ap.add_argument("--instances", type=int, default=60)
    ap.add_argument("--samples", type=int, default=6000, help="training samples for the throughput figure")
    ap.add_argument("--no-record", action="store_true")
    ap.add_argument("--reject-study", metavar="DATA", help="instead: reject class vs threshold on DATA")
    ap.add_argument("--size-study", metavar="DATA", help="instead: small vs large GestureNet accuracy on DATA")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--size-rows", type=int, default=3, help="size study: first N configurations only")
    args = ap.parse_args()
    for flag, fn, name, title in ((args.reject_study, reject_study, "models-reject", "Models: reject class vs threshold"),
                                  (args.size_study, size_study, "models-size", "Models: what the CPU-sized network costs")):
        if flag:
            extra = {"rows_n": args.size_rows} if fn is size_study else {}
            text = fn(flag, args.epochs, args.threads, **extra)
            cmd = (f".venv/bin/python benchmarks/bench_models.py --{name.split('-')[1]}-study {flag} "
                   f"--epochs {args.epochs} --threads {args.threads}"
                   + (f" --size-rows {args.size_rows}" if fn is size_study else ""))
            print(text) if args.no_record else record(name, title, cmd, text)
            return
    torch.set_num_threads(1)
    data, source = instances(args.data, args.instances)
    tp = build_pipeline("torch")
    with tempfile.TemporaryDirectory() as tmp:
        wvm = tp.save(Path(tmp) / "model.wvm")
        onnx = Path(tmp) / "model.onnx"
        tp.export_onnx(onnx)
        sizes = {"bundle .wvm": wvm.stat().st_size, "ONNX graph": onnx.stat().st_size}
        op = build_pipeline("onnx", onnx_path=onnx)
        x = np.random.default_rng(0).random((4, *tp.spec.shape), dtype=np.float32)
        agree = float(np.abs(tp.probabilities(x) - op.probabilities(x)).max())
        lat_t = latency(tp, data)
        lat_o = latency(op, data)
    usable = sum(featurize(f, tp.spec).usable for f in data)
    load0 = os.getloadavg()[0]
    thr = {t: train_throughput(args.samples, t) for t in (1, 2)}
    load = os.getloadavg()[0]

    rows = ["| backend | features (align + spectrograms) | enhancer + classifier | full pipeline median | p90 |",
            "|---|---|---|---|---|"]
    for name, lat in (("torch", lat_t), ("onnxruntime", lat_o)):
        rows.append(f"| {name} | {lat['features']:.3f} ms | {lat['model']:.3f} ms | **{lat['total']:.3f} ms** | "
                    f"{lat['total_p90']:.3f} ms |")
    body = [f"Inference, batch 1, one thread, {len(data)} instances x 3 from {source} ({usable} usable); "
            f"input {tp.spec.shape}, GestureNet+DBCA with enhancer (ngf {EnhancerConfig().ngf}, "
            f"{EnhancerConfig().n_blocks} residual blocks). onnxruntime vs torch max |dp| = {agree:.1e}. "
            "Target: <= 2 ms median with onnxruntime (paper: 5.45 ms on an RTX 2070).", "", *rows, "",
            "| file | size |", "|---|---|",
            *[f"| {k} | {v / 1e6:.3f} MB |" for k, v in sizes.items()],
            "", "Target: bundle <= 10 MB (paper: 124.6 MB).", "",
            f"Training throughput, batch 64, {args.samples} samples, 1 and 2 torch threads. Wall-clock samples/s "
            f"and samples per CPU-second of this process (the load average was {load0:.1f} before and {load:.1f} "
            "after: the 2 cores are shared with other jobs, and with more runnable jobs than cores a 2-thread torch "
            "run waits for its second thread, so its wall figure collapses; the CPU-second figure is the one that "
            "carries over to an idle machine):", "",
            "| model | 1 thread: samples/s | 1 thread: per CPU-s | 2 threads: samples/s | 2 threads: per CPU-s |",
            "|---|---|---|---|---|"]
    for k in thr[1]:
        (w1, c1), (w2, c2) = thr[1][k], thr[2][k]
        body.append(f"| {k} | {w1:.0f} | {c1:.0f} | {w2:.0f} | {c2:.0f} |")
    body.append("")
    body.append("Target: >= 1,500 samples/s for GestureNet on 2 cores (one 70-epoch run on 6,000 samples in <= 5 min). "
                f"Enhancer default schedule: {EnhancerConfig().iterations} iterations x {EnhancerConfig().batch_size}.")
    text = "\n".join(body)
    if args.no_record:
        print(text)
    else:
        record("models", "Models: inference latency, file sizes, training throughput",
               ".venv/bin/python benchmarks/bench_models.py", text)


if __name__ == "__main__":
    main()
