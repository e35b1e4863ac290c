"""``waveman evaluate cross-position`` and ``waveman evaluate cross-distance``: each flag sets the
field of the same name of the protocol's config (:mod:`waveman.evaluate.config`); ``--config FILE``
reads the others from a TOML file."""

from __future__ import annotations

import argparse
import shlex
import sys

from ..progress import add_quiet_argument, drawing
from .config import RECIPES, CrossDistanceConfig, CrossPositionConfig, describe, load
from .crossdistance import cross_distance
from .crossposition import cross_position
from .recording_streams import evaluate_recording_streams
from .recordings import evaluate_recordings

SCHEDULES = ("paper", "quick")
SCHEDULE_HELP = "training schedule: paper (the paper's 70 epochs) or quick (a few epochs: tests, CI)"


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated distances in metres, got {text!r}") from None


def _names(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def register(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="the paper's evaluation protocols (tables, figures, results.json)")
    sub = p.add_subparsers(dest="evaluate_command", metavar="PROTOCOL")

    cp = sub.add_parser("cross-position", help="Tables I-IV, reject rate and figures on a simulated dataset",
                        description="Train at some positions of a simulated room, test at the others. Every run "
                                    "writes OUT/config.toml, results.json and report.md; a rerun resumes.")
    cp.add_argument("--config", metavar="RUN.toml", help="read the settings from this file (flags override it)")
    cp.add_argument("--data", help="dataset file (waveman simulate), e.g. data/paper.h5")
    cp.add_argument("--out", help="report folder, e.g. reports/paper")
    cp.add_argument("--preset", choices=SCHEDULES, help=SCHEDULE_HELP + " (default paper)")
    cp.add_argument("--seeds", type=int, help="number of seeds, 0..N-1 (default 1)")
    cp.add_argument("--tables", type=_names, help="a subset of cross_position,ablation,comparison (default all)")
    cp.add_argument("--executor", choices=("local", "ray"), help="local process pool (default) or a Ray cluster")
    cp.add_argument("--workers", type=int, help="local executor: processes (default: one per CPU)")
    cp.add_argument("--ray-address", help="join this Ray cluster (default: start a local one)")
    cp.add_argument("--epochs", type=int, help="override the schedule's epochs")
    cp.add_argument("--no-figures", dest="figures", action="store_false", default=None, help="skip the PNG figures")
    cp.add_argument("--no-streams", dest="streams", action="store_false", default=None,
                    help="skip scoring each model on continuous streams as the runtime runs it")
    cp.add_argument("--docs", help="also write this page's section (docs/results.md)")
    add_quiet_argument(cp)
    cp.set_defaults(func=_cross_position)

    cd = sub.add_parser("cross-distance", help="train at near distances, test at far ones (real recordings)",
                        description="Train on recordings at near distances, test at far ones and on participants "
                                    "never trained on. Every run writes OUT/config.toml, results.json and "
                                    "report.md; a rerun resumes. Recipes: "
                                    + "; ".join(f"{k}: {describe(k)}" for k in RECIPES) + ".")
    cd.add_argument("--config", metavar="RUN.toml", help="read the settings from this file (flags override it)")
    cd.add_argument("--data", help="folder of recordings (mHomeGes layout: longGes_<d>m/<user>/...)")
    cd.add_argument("--test-data", help="folder to test on (default: --data)")
    cd.add_argument("--out", help="report folder")
    cd.add_argument("--recipe", choices=tuple(RECIPES),
                    help="named settings: plain, or cotrain (the adopted real-data recipe); default plain")
    cd.add_argument("--preset", choices=SCHEDULES, help=SCHEDULE_HELP + " (default paper)")
    cd.add_argument("--seeds", type=int, help="number of seeds, 0..N-1 (default 1)")
    cd.add_argument("--train-distances", type=_floats, metavar="M,M,...", help="metres (default 1.2,1.35,1.5,1.65)")
    cd.add_argument("--test-distances", type=_floats, metavar="M,M,...", help="metres (default 2.55,2.7,2.85,3)")
    cd.add_argument("--holdout-users", type=_names, metavar="U,U,...",
                    help="participants left out of training altogether (default 813,816; '' for none)")
    cd.add_argument("--methods", type=_names, metavar="NAME,...",
                    help="registered methods (waveman.methods); default: the recipe's")
    cd.add_argument("--workers", type=int, help="jobs trained at once (default: one per CPU); results do not depend on it")
    cd.add_argument("--docs", help="also write this page's section (docs/results.md)")
    add_quiet_argument(cd)
    cd.set_defaults(func=_cross_distance)

    rc = sub.add_parser("recordings", help="score a bundle on real recordings, per repetition or streamed",
                        description="--mode instances: every repetition of the recordings (mHomeGes layout; each "
                                    "file's last segment left out) goes through the bundle. --mode stream: each "
                                    "file is streamed through the runtime as waveman serve runs it, and its sent "
                                    "commands are scored against the repetitions (false commands per minute too, "
                                    "also on dailyRandom/). Writes OUT/results.json, report.md and predictions.csv.")
    rc.add_argument("--model", required=True, help="model bundle (.wvm)")
    rc.add_argument("--data", required=True, help="folder of recordings (longGes_<d>m/<user>/point_*.csv[.gz])")
    rc.add_argument("--out", required=True, help="report folder")
    rc.add_argument("--distances", type=_floats, metavar="M,M,...", help="only these distances, metres (default all)")
    rc.add_argument("--users", type=_names, metavar="U,...", help="only these participants: 806 or U806 (default all)")
    rc.add_argument("--mode", choices=("instances", "stream"), default="instances",
                    help="instances: pre-cut repetitions (default); stream: whole files through the runtime")
    rc.add_argument("--resample", action="store_true",
                    help="resample the recordings to the bundle's frame period (nearest frame) instead of refusing")
    rc.add_argument("--adapt", choices=("none", "online"), default="none",
                    help="stream mode: online session adaptation as `waveman serve --adapt online` runs it, one "
                         "adapter per participant over their files in order")
    rc.add_argument("--threshold", type=float, default=None,
                    help="stream mode: the confidence threshold, as `waveman serve --threshold` (default serve's, 0.5)")
    rc.add_argument("--enroll", type=int, default=0, metavar="K",
                    help="stream mode: first enrol each participant with their first K repetitions of every gesture "
                         "(`waveman enroll`), which are then not scored")
    add_quiet_argument(rc)
    rc.set_defaults(func=_recordings)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _command() -> str:
    return "waveman " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv and "waveman" in sys.argv[0] \
        else " ".join(shlex.quote(a) for a in sys.argv)


def _flags(args, names) -> dict:
    return {k: getattr(args, k) for k in names}


def _cross_position(args) -> int:
    cfg = load(CrossPositionConfig, args.config, **_flags(args, (
        "data", "out", "preset", "seeds", "tables", "executor", "workers", "ray_address", "epochs", "figures", "docs",
        "streams")))
    cross_position(cfg, command=_command(), progress=drawing(not args.quiet))
    print(f"wrote {cfg.out}/results.json and {cfg.out}/report.md")
    return 0


def _cross_distance(args) -> int:
    cfg = load(CrossDistanceConfig, args.config, **_flags(args, (
        "data", "test_data", "out", "recipe", "preset", "seeds", "train_distances", "test_distances",
        "holdout_users", "methods", "workers", "docs")))
    cross_distance(cfg, command=_command(), progress=drawing(not args.quiet))
    print(f"wrote {cfg.out}/results.json and {cfg.out}/report.md")
    return 0


def _recordings(args) -> int:
    if args.mode == "stream":
        res = evaluate_recording_streams(args.model, args.data, args.out, distances=args.distances, users=args.users,
                                         resample=args.resample, progress=drawing(not args.quiet), adapt=args.adapt,
                                         enroll=args.enroll, threshold=args.threshold)
    elif args.adapt != "none" or args.enroll or args.threshold is not None:
        raise ValueError("--adapt, --enroll and --threshold go with --mode stream (the runtime's decisions)")
    else:
        res = evaluate_recordings(args.model, args.data, args.out, distances=args.distances, users=args.users,
                                  resample=args.resample, progress=drawing(not args.quiet))
    accuracy = "n/a" if res["accuracy"] is None else f"{res['accuracy']:.1%}"
    rates = "".join(f"; false commands {v:.3f}/min ({k})" for k, v in res.get("false_commands_per_min", {}).items()
                    if v is not None)
    print(f"accuracy {accuracy} over {res['n']} repetitions{rates}; wrote {args.out}/results.json and "
          f"{args.out}/report.md")
    return 0
