"""``waveman serve`` (the online loop) and ``waveman demo`` (a scripted room, end to end)."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
from pathlib import Path

from ..io.sources import open_source
from ..pipeline import load_pipeline
from ..robot.protocol import Sender, load_key, parse_address
from ..ros2 import options as ros2_options
from ..ros2.outputs import open_outputs
from .adapt import OnlineAdapter
from .demo import run_demo
from .segment import load_segment_config
from .serve import DecisionConfig, Recogniser, drop_frames, print_decision, run

log = logging.getLogger(__name__)

DEFAULT_UDP = "127.0.0.1:9870"


def register(subparsers) -> None:
    p = subparsers.add_parser("serve", help="run the online recogniser on a frame source and send signed UDP commands",
                              description="Segment a frame stream, classify each segment and send accepted "
                                          "gestures to the robot bridge over signed UDP.")
    p.add_argument("--source", required=True,
                   help="sim:SCRIPT.toml | replay:DATA.h5 | mhomeges:FILE.csv[.gz] | ti:/dev/ttyUSB0[,DATA] | tlv:FILE.bin"
                        " | mcap:FILE.mcap")
    p.add_argument("--model", help="model bundle (.wvm), or a bundled model by name: default (the simulator's "
                                   "five gestures), mhomeges (the ten mHomeGes gestures, IWR1443); default: default")
    p.add_argument("--udp", default=DEFAULT_UDP, metavar="HOST:PORT", help=f"robot bridge address (default {DEFAULT_UDP})")
    p.add_argument("--key-file", help="file holding the shared key (else $WAVEMAN_KEY)")
    p.add_argument("--insecure", action="store_true", help="send unsigned datagrams when no key is given")
    p.add_argument("--fast", action="store_true", help="run a recorded or simulated source as fast as possible, then exit")
    p.add_argument("--print", action="store_true", help="write each decision as a JSON line on stdout")
    p.add_argument("--cfg", help="TI .cfg for ti: (sent to the board) and tlv: (frame period, Doppler scale)")
    p.add_argument("--no-config", action="store_true",
                   help="ti: use a board that is already configured and streaming (nothing is sent to it)")
    p.add_argument("--segment", default="default",
                   help="segmentation: a preset (default, mhomeges) or a TOML file of SegmentConfig fields")
    p.add_argument("--adapt", choices=("none", "online"), default="none",
                   help="online: answer each person at each place with the statistics of what that session has "
                        "shown so far, and self-train a copy of the model on the sessions' answers in the "
                        "background (a bundle trained with `waveman train --recipe real`); default none")
    p.add_argument("--threshold", type=float, default=0.5, help="confidence threshold (default 0.5)")
    p.add_argument("--cooldown-s", type=float, default=1.0, help="the same gesture is not sent twice within this")
    p.add_argument("--seed", type=int, help="seed of a sim: source")
    p.add_argument("--drop-frames", type=float, default=0.0, metavar="FRACTION",
                   help="lose this fraction of frames at random (robustness tests)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads (default 1: reproducible, leaves cores to the radar)")
    p.add_argument("--backend", choices=("onnx", "torch"), default="onnx",
                   help="inference engine (default onnx: the same graph, faster on a CPU)")
    ros2_options.add_arguments(p)
    p.set_defaults(func=cmd_serve)

    d = subparsers.add_parser("demo", help="scripted simulated room -> serve -> UDP loopback -> robot bridge (log)",
                              description="Run the whole online loop on a scripted simulated room with the bundled "
                                          "default model, and print each decision and each robot action.")
    d.add_argument("--out", default="demo_out", help="folder for the script, decisions, actions and summary")
    d.add_argument("--model", help="model bundle (.wvm); default: the bundled default model")
    d.add_argument("--realtime", action="store_true", help="pace the room at 20 frames/s (default: as fast as possible)")
    d.add_argument("--script", help="a scene script TOML instead of the built-in demo room")
    d.add_argument("--seed", type=int, help="seed of the simulated room")
    d.set_defaults(func=cmd_demo)


def cmd_serve(args: argparse.Namespace) -> int:
    # cheap checks first, in the order of the command line; the model (seconds to load) last
    live = args.source.partition(":")[0] == "ti"
    if args.fast and live:
        raise ValueError("--fast: a live ti: source runs at the radar's pace")
    if args.threads < 1:
        raise ValueError(f"--threads: must be >= 1, got {args.threads}")
    with contextlib.ExitStack() as stack:
        def source():
            return stack.enter_context(open_source(args.source, realtime=not args.fast, ti_cfg=args.cfg,
                                                   seed=args.seed, configure=not args.no_config))

        src = None if live else source()  # a file source is checked now; a board is started last
        key = load_key(args.key_file)
        target = parse_address(args.udp)
        seg = load_segment_config(args.segment)
        ros2_domain = ros2_options.domain(args)
        ros2_options.check_record(args.record)
        decision = DecisionConfig(confidence_threshold=args.threshold, cooldown_s=args.cooldown_s)
        sender = Sender(target, key, insecure=args.insecure)  # refuses a missing key unless --insecure
        stack.callback(sender.close)
        pipeline = load_pipeline(args.model, args.threads, args.backend)
        adapter = None
        if args.adapt == "online":
            adapter = OnlineAdapter(pipeline)  # refuses a bundle of absolute inputs
            stack.callback(adapter.close)
        src = src or source()
        pipeline.check_frame_period(src.frame_period_s)
        if src.link is not None:  # a live board: one line each time its link goes down or comes back
            def say(link) -> None:
                if link.notable:
                    log.warning(f"waveman serve: warning: {link.describe()}")

            src.link.subscribe(say)
        recogniser = Recogniser(pipeline, src.frame_period_s, seg, decision, adapter)
        frames = src.frames_with_truth()
        if args.drop_frames:
            frames = drop_frames(frames, args.drop_frames, seed=args.seed or 0)
        log.info(json.dumps({"event": "serving", "source": args.source, "udp": f"{target[0]}:{target[1]}",
                             "signed": key is not None, "frame_period_s": src.frame_period_s}))
        hooks = _ros2_hooks(args, ros2_domain, src, stack, print_decision() if args.print else None)
        result = run(frames, recogniser, sender, **hooks)
    log.info(json.dumps(result.summary()))
    return 0


def _ros2_hooks(args, ros2_domain, src, stack, on_decision) -> dict:
    """``run``'s ``on_decision``/``on_frame`` with the ``--ros2`` publisher and ``--record`` recorder added."""
    outputs = open_outputs(ros2_domain=ros2_domain, record=args.record, frame_period_s=src.frame_period_s,
                           source=args.source, wait_s=args.ros2_wait_s)
    if outputs is None:
        return {"on_decision": on_decision}
    stack.callback(outputs.close)

    def decided(d) -> None:
        if on_decision is not None:
            on_decision(d)
        outputs.decision(d)

    return {"on_decision": decided, "on_frame": outputs.frame}


def cmd_demo(args: argparse.Namespace) -> int:
    summary = run_demo(Path(args.out), model=args.model, realtime=args.realtime, script=args.script, seed=args.seed)
    return 0 if summary["ok"] else 1
