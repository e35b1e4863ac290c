"""``waveman dashboard`` (the live web page) and ``waveman collect`` (guided recording in a terminal)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import queue
import sys
import threading
from pathlib import Path
from typing import Any, Callable

from ..configio import ConfigError
from ..io.dataset import open_dataset
from ..io.sources import open_source
from ..pipeline import load_pipeline
from ..radar.config import RadarConfig
from ..robot.protocol import Sender, load_key, parse_address
from ..ros2 import options as ros2_options
from ..ros2.outputs import open_outputs
from ..runtime.adapt import OnlineAdapter
from ..runtime.segment import GestureSegmenter, load_segment_config
from ..runtime.serve import DecisionConfig, Recogniser
from ..scene.script import load_script
from .collect import CollectionPlan, CollectionSession, check_output, parse_gestures
from .collect_record import CollectRecorder, hold_s
from .live import FeatureView, SourceRunner
from .rangedoppler import RangeDopplerConfig
from .robot_link import robot_state_reader
from .server import LOOPBACK_NAMES, Dashboard, make_server


def _add_source_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--source", required=True,
                   help="frame source: sim:SCRIPT.toml, replay:DATA.h5, mhomeges:FILE.csv[.gz], ti:/dev/ttyUSB0, "
                        "tlv:FILE.bin, mcap:FILE.mcap")
    p.add_argument("--cfg", dest="ti_cfg", default=None, help="TI mmWave .cfg sent to a ti: board")
    p.add_argument("--no-config", action="store_true",
                   help="ti: use a board that is already configured and streaming (nothing is sent to it)")
    p.add_argument("--seed", type=int, default=None, help="random seed of a sim: source")
    p.add_argument("--fast", action="store_true", help="run a sim:/replay: source as fast as possible, not in real time")
    p.add_argument("--segment", default=None,
                   help="segmentation preset (default, mhomeges) or SegmentConfig TOML; default: mhomeges for "
                        "mhomeges: sources, else default")


def register(subparsers) -> None:
    p = subparsers.add_parser("dashboard", help="live web dashboard of a radar source (127.0.0.1 by default)",
                              description="Serve a local web page showing the live point cloud, user position, "
                                          "spectrograms, decisions, the robot's state and a Record panel.")
    _add_source_args(p)
    p.add_argument("--model", default=None, help="pipeline bundle (.wvm); default: the bundled model")
    p.add_argument("--no-model", action="store_true", help="show the stream and record without a recogniser")
    p.add_argument("--threshold", type=float, default=0.5, help="confidence threshold (as waveman serve)")
    p.add_argument("--cooldown-s", type=float, default=1.0, help="the same gesture is not accepted twice within this")
    p.add_argument("--threads", type=int, default=1, help="inference threads")
    p.add_argument("--adapt", choices=("none", "online"), default="none",
                   help="online: session adaptation as `waveman serve --adapt online` runs it (a bundle trained "
                        "with `waveman train --recipe real`); default none")
    p.add_argument("--udp", default=None, metavar="HOST:PORT",
                   help="also send accepted gestures (signed UDP, as waveman serve) to this robot bridge")
    p.add_argument("--key-file", help="shared key for --udp (else $WAVEMAN_KEY)")
    p.add_argument("--insecure", action="store_true", help="--udp without a key: send unsigned datagrams")
    p.add_argument("--robot", default=None, metavar="HOST:PORT",
                   help="read-only state endpoint (GET /state) of a `waveman robot --backend sim` bridge to show")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this computer only)")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--record-dir", default=".", help="folder the Record panel writes its .h5 files into")
    p.add_argument("--trail-frames", type=int, default=8,
                   help="past frames the point-cloud views show, fading, behind the current one (0-100)")
    p.add_argument("--rd-half-life-s", type=float, default=0.5,
                   help="seconds in which the range-Doppler view of a vanished reflector fades to half (0-60)")
    ros2_options.add_arguments(p)
    p.set_defaults(func=cmd_dashboard)

    c = subparsers.add_parser("collect", help="guided recording of labelled gestures into an HDF5 dataset",
                              description="Prompt the person for each gesture repetition, segment it from the live "
                                          "stream, ask accept/redo, and append it atomically to --out.")
    _add_source_args(c)
    c.add_argument("--out", required=True, type=Path, help="dataset file to create or append to (.h5)")
    c.add_argument("--gestures", default="wave", help="comma-separated gestures, e.g. wave,push")
    c.add_argument("--repetitions", type=int, default=20, help="repetitions of each gesture")
    c.add_argument("--participant", default="R001", help="participant id stored with every sample")
    c.add_argument("--position-name", default="free", help="name of the place the person stands (e.g. sofa)")
    c.add_argument("--posture", default="standing")
    c.add_argument("--countdown-s", type=float, default=3.0, help="seconds of 3, 2, 1 before each repetition")
    c.add_argument("--timeout-s", type=float, default=8.0, help="seconds to wait for the gesture before asking again")
    c.add_argument("--yes", action="store_true", help="accept every captured repetition without asking")
    c.add_argument("--record", metavar="FILE.mcap",
                   help="also record the streamed frames to an MCAP file (ROS 2 schemas), with the accepted "
                        "repetitions' gestures as ground truth")
    c.set_defaults(func=cmd_collect)


def open_frame_source(args) -> Any:
    return open_source(args.source, realtime=not args.fast, ti_cfg=args.ti_cfg, seed=args.seed,
                       configure=not args.no_config)


def segmenter_factory(args, source) -> Callable[[], Any]:
    """Fresh GestureSegmenters for this source (the mhomeges preset bridges its empty frames)."""
    name = args.segment or ("mhomeges" if args.source.startswith("mhomeges:") else "default")
    config = load_segment_config(name)
    return lambda: GestureSegmenter(config, source.frame_period_s)


#: Radar assumed for a source that does not say: mHomeGes was recorded with an IWR1443; a
#: live TI board is taken to be the 60 GHz IWR6843 (only the page's field of view depends on it).
SOURCE_RADAR = {"mhomeges": "iwr1443", "ti": "iwr6843", "tlv": "iwr6843"}


def source_radar(spec: str, source: Any) -> tuple[Any, dict, float | None]:
    """(RadarConfig to draw, radar_config dict for recorded files, radar height in m or None).

    A sim: script names its radar and mounting height; a replay: dataset carries its radar
    config; the other sources get :data:`SOURCE_RADAR`, with the source's frame period.
    """
    scheme, _, path = spec.partition(":")
    if scheme == "sim":
        script = load_script(path)
        cfg = script.radar_config
        return cfg, cfg.to_dict(), script.radar.height_m
    if scheme == "replay":
        stored = open_dataset(path, in_memory=False).radar_config
        try:
            cfg = RadarConfig.from_dict(stored)
        except (ConfigError, TypeError, ValueError):
            cfg = RadarConfig()  # a partial config: draw the paper's radar, keep the file's dict
        return cfg, dict(stored), None
    cfg = RadarConfig.preset(SOURCE_RADAR.get(scheme, "mercury60"))
    if abs(cfg.frame_period_s - source.frame_period_s) > 1e-9:
        try:
            cfg = dataclasses.replace(cfg, frame_period_s=source.frame_period_s)
        except ConfigError:
            pass
    return cfg, cfg.to_dict(), None


def allowed_hosts(bind: str) -> tuple[str, ...]:
    """Host names to answer to: the loopback names when bound to loopback, else any (the user chose a LAN)."""
    if bind in LOOPBACK_NAMES:
        return LOOPBACK_NAMES
    return ("*",)


def build_dashboard(args):
    """(Dashboard, cleanup) from the ``waveman dashboard`` arguments; cleanup() closes the source, the
    sender and the ``--ros2``/``--record`` outputs."""
    record_dir = Path(args.record_dir)
    if not record_dir.is_dir():
        raise ValueError(f"--record-dir: {record_dir} is not a folder")
    if not 0 < args.port < 65536:
        raise ValueError(f"--port: {args.port} is not a TCP port")
    if not 0 <= args.trail_frames <= 100:
        raise ValueError(f"--trail-frames: must be in 0..100, got {args.trail_frames}")
    if not 0 <= args.rd_half_life_s <= 60:  # also refuses nan
        raise ValueError(f"--rd-half-life-s: must be in 0..60 s, got {args.rd_half_life_s}")
    domain = ros2_options.domain(args)
    ros2_options.check_record(args.record)
    robot = robot_state_reader(*parse_address(args.robot)) if args.robot else None
    pipeline = recogniser_factory = adapter = None
    if not args.no_model:
        pipeline = load_pipeline(args.model, args.threads)
        decision = DecisionConfig(confidence_threshold=args.threshold, cooldown_s=args.cooldown_s)
        if args.adapt == "online":  # one adapter for the dashboard's life: a restarted source keeps its sessions
            adapter = OnlineAdapter(pipeline)  # refuses a bundle of absolute inputs
    sender = None
    if args.udp:
        sender = Sender(parse_address(args.udp), load_key(args.key_file), insecure=args.insecure)
    source = open_frame_source(args)  # opened now so a bad spec fails before the server starts
    new_segmenter = segmenter_factory(args, source)
    if pipeline is not None:
        seg = new_segmenter().config
        recogniser_factory = lambda: Recogniser(pipeline, source.frame_period_s, seg, decision, adapter)  # noqa: E731
    radar, radar_dict, height_m = source_radar(args.source, source)
    features = FeatureView.for_pipeline(pipeline)
    outputs = open_outputs(ros2_domain=domain, record=args.record, frame_period_s=source.frame_period_s,
                           source=args.source, wait_s=args.ros2_wait_s)
    try:
        dash = Dashboard(lambda: source, new_segmenter, recogniser_factory, features=features,
                         sender=sender, robot_state=robot, radar=radar, radar_record=radar_dict, record_dir=record_dir,
                         title=args.source, radar_height_m=height_m,
                         allowed_hosts=allowed_hosts(args.host), trail_frames=args.trail_frames,
                         range_doppler=RangeDopplerConfig.for_radar(radar, half_life_s=args.rd_half_life_s),
                         outputs=outputs)
    except BaseException:
        if outputs is not None:
            outputs.close()
        raise

    def cleanup() -> None:
        source.close()
        if adapter is not None:
            adapter.close()
        if sender is not None:
            sender.close()
        if outputs is not None:  # after the source thread ended: it writes to them
            outputs.close()

    return dash, cleanup


def cmd_dashboard(args) -> int:
    dash, cleanup = build_dashboard(args)
    print(f"waveman dashboard: http://{args.host}:{args.port}/  (source {args.source}; Ctrl-C stops)", file=sys.stderr)
    try:
        make_server(dash, args.host, args.port).run()
    except KeyboardInterrupt:  # uvicorn re-raises Ctrl-C after its graceful shutdown: the normal way to stop
        pass
    finally:
        cleanup()
    return 0


class _Prompter:
    """Prints the countdown as "perform WAVE now: 3, 2, 1, go" and queues reviews for the terminal."""

    def __init__(self, out=None):
        self.out = out if out is not None else sys.stderr
        self.reviews: queue.Queue = queue.Queue()
        self._key = None
        self._said = None

    def __call__(self, status: dict) -> None:
        state = status["state"]
        said = (status["message"], status["saved"], status["missed"])
        if status["message"] and state != "review" and said != self._said:
            self._said = said
            self._newline()
            print(f"  {status['message']}", file=self.out)
        if state == "countdown":
            key = (status["gesture"], status["repetition"], status["saved"], status["missed"])
            count = status["prompt"].rpartition(": ")[2]
            if key != self._key:
                self._newline()
                self._key = key
                print(f"[{status['saved'] + 1}/{status['total']}] perform {status['gesture'].upper()} now: {count}",
                      end="", file=self.out, flush=True)
            elif count.isdigit():
                print(f", {count}", end="", file=self.out, flush=True)
        elif state == "perform":
            print(", go!" if self._key else f"perform {status['gesture'].upper()} now", file=self.out, flush=True)
            self._key = None
        elif state == "review":
            self.reviews.put(status)
        else:
            self._newline()
            self.reviews.put(None)  # done, stopped or error: wake the terminal loop

    def _newline(self) -> None:
        if self._key is not None:
            print(file=self.out)
            self._key = None


def cmd_collect(args) -> int:
    plan = CollectionPlan(out=args.out, gestures=parse_gestures(args.gestures), repetitions=args.repetitions,
                          participant=args.participant, position_name=args.position_name, posture=args.posture,
                          countdown_s=args.countdown_s, timeout_s=args.timeout_s)
    check_output(plan.out)
    ros2_options.check_record(args.record)
    source = open_frame_source(args)
    if getattr(source, "link", None) is not None:  # a live board: say when its link goes down and comes back
        def say(link) -> None:
            if link.notable:
                print(f"\n  waveman collect: {link.describe()}", file=sys.stderr)

        source.link.subscribe(say)
    prompter = _Prompter()
    session = CollectionSession(plan, segmenter_factory(args, source)(),
                                radar_config=source_radar(args.source, source)[1],
                                on_change=prompter, auto_accept=args.yes)
    ended = threading.Event()

    def on_end(error) -> None:
        ended.set()
        prompter.reviews.put(None)

    listeners, recorder = [session.push], None
    if args.record:  # opened last: nothing below fails before the loop, which closes it
        outputs = open_outputs(record=args.record, frame_period_s=source.frame_period_s, source=args.source)
        recorder = CollectRecorder(outputs, plan, hold_s(session.segmenter))
        session.on_take = recorder.take
        listeners.insert(0, lambda frame: session.done or recorder.frame(frame))  # the session's frames only
    runner = SourceRunner(source, listeners, on_end=on_end)
    print(f"recording {plan.total} repetitions ({', '.join(plan.gestures)} x {plan.repetitions}) "
          f"of {plan.participant} at {plan.position_name!r} into {plan.out}", file=sys.stderr)
    runner.start()
    try:
        while not session.done:
            status = prompter.reviews.get()
            if status is None:
                if ended.is_set() and not session.done:
                    session.stop()  # the source ended before the plan was complete
                continue
            t = status["take"]
            answer = input(f"{status['prompt']} ({t['frames']} frames, {t['duration_s']:.2f} s) "
                           f"[A]ccept/[r]edo/[q]uit: ").strip().lower()
            if answer in ("q", "quit"):
                session.stop()
            elif answer in ("r", "redo"):
                session.redo()
            else:
                session.accept()
    finally:
        runner.stop()
        if recorder is not None:
            recorder.close()
            recorder.outputs.close()
            print(json.dumps(recorder.summary()), file=sys.stderr)
    print(session.prompt(), file=sys.stderr)
    if runner.error is not None:
        raise ValueError(f"--source {args.source}: {runner.error}")
    return 0 if session.state == "done" else 1
