"""``waveman evaluate cross-position`` and ``waveman evaluate cross-distance``."""

from __future__ import annotations

import argparse
import os
import shlex
import sys


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated distances in metres, got {text!r}") from None


def _names(text: str) -> list[str]:
    return [v.strip() for v in text.split(",") if v.strip()]


def register(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="the paper's evaluation protocols (tables, figures, results.json)")
    sub = p.add_subparsers(dest="evaluate_command", metavar="PROTOCOL")

    cp = sub.add_parser("cross-position", help="Tables I-IV, reject rate and figures on a simulated dataset")
    cp.add_argument("--data", required=True, help="dataset file (waveman simulate), e.g. data/paper.h5")
    cp.add_argument("--out", required=True, help="report folder, e.g. reports/paper")
    cp.add_argument("--seeds", type=int, default=1, help="number of seeds (0..N-1); default 1")
    cp.add_argument("--preset", choices=("quick", "full"), default="full",
                    help="full: the paper's training schedule; quick: a few epochs (tests, CI)")
    cp.add_argument("--tables", default="cross_position,ablation,comparison",
                    help="comma-separated subset of cross_position, ablation, comparison")
    cp.add_argument("--executor", choices=("local", "ray"), default="local")
    cp.add_argument("--workers", type=int, default=None, help="local executor: processes (default: CPU count)")
    cp.add_argument("--ray-address", default=None, help="join this Ray cluster (default: start a local one)")
    cp.add_argument("--epochs", type=int, default=None, help="override the preset's epochs")
    cp.add_argument("--enhancer-iterations", type=int, default=None, help="override the preset's enhancer iterations")
    cp.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    cp.add_argument("--docs", default=None, help="also write this Markdown page (docs/results.md section)")
    cp.set_defaults(func=_cross_position)

    from .crossdistance import ALIGNED_CHANNELS, MHOMEGES_TRAIN, TEST_DISTANCES, TRAIN_DISTANCES

    cd = sub.add_parser("cross-distance", help="train at near distances, test at far ones (mHomeGes recordings)")
    cd.add_argument("--train-data", required=True, help="mHomeGes folder holding longGes_<d>m/<user>/...")
    cd.add_argument("--test-data", required=True, help="mHomeGes folder to test on (may equal --train-data)")
    cd.add_argument("--train-distances", type=_floats, default=list(TRAIN_DISTANCES),
                    help="metres (default: %(default)s); other distances write their own docs section")
    cd.add_argument("--test-distances", type=_floats, default=list(TEST_DISTANCES), help="metres (default: %(default)s)")
    cd.add_argument("--holdout-users", type=_names, default=[],
                    help="participants (e.g. 813,816) left out of training altogether")
    cd.add_argument("--keep-trailing", action="store_true",
                    help="keep each file's last segment, the volunteer walking to stop the recording (left out "
                         "by default; waveman.io.mhomeges)")
    cd.add_argument("--aligned-channels", type=_names, default=list(ALIGNED_CHANNELS),
                    help="spectrogram channels of the aligned methods (default: %(default)s; DT,XT,ZT are the "
                         "simulated-data ones); others write their own docs section")
    cd.add_argument("--leave-one-distance-out", action="store_true",
                    help="for every distance of --test-distances: train on all other distances of the train folder")
    cd.add_argument("--methods", type=_names, default=["baseline", "ours"],
                    help="variants of the cross-position protocol: baseline, ours, the Table III ablation rows "
                         "(alignment, alignment+enhancement, attention) and the Table IV methods")
    cd.add_argument("--seeds", type=int, default=1)
    cd.add_argument("--preset", choices=("quick", "full"), default="full")
    cd.add_argument("--epochs", type=int, default=None)
    cd.add_argument("--enhancer-iterations", type=int, default=None, help="override the preset's enhancer iterations")
    cd.add_argument("--training", choices=("plain", "augmented"), default="plain",
                    help="augmented: train 'ours' with the spectrogram augmentations of "
                         "waveman.evaluate.crossdistance.MHOMEGES_TRAIN")
    cd.add_argument("--augment-keep", type=_floats, default=None, metavar="LOW,HIGH",
                    help="with --training augmented: the range of the point-dropout keep probability (default "
                         + ",".join(f"{v:g}" for v in MHOMEGES_TRAIN["ours"]["augment"]["keep"])
                         + ", waveman.evaluate.crossdistance.MHOMEGES_TRAIN)")
    cd.add_argument("--far-views", type=_floats, default=[], metavar="DB,DB,...",
                    help="with --training augmented: the augmented methods also train on their instances as the "
                         "radar would see them farther away, every reflection DB weaker (e.g. 3,6,9; 40 log10(R'/R), "
                         "waveman.features.attenuate)")
    cd.add_argument("--yaw-views", type=_floats, default=[], metavar="DEG,DEG,...",
                    help="with --training augmented: the augmented methods also train on their instances turned by "
                         "plus and minus each angle about their vertical axis, as if made facing off the radar's axis "
                         "(e.g. 15,30; waveman.features.align.turn)")
    cd.add_argument("--adapt", choices=("none", "session", "self", "self-pooled", "co-pooled"), default="none",
                    help="session: test with unsupervised per-session adaptation (session centring + AdaBN, "
                         "waveman.train.adapt); self: the same plus self-training on each session's balanced, "
                         "confident answers; self-pooled: self-training on the answers of all test sessions "
                         "at once; co-pooled: the aligned methods self-train on labels from their own and the "
                         "baseline's answers (co-training; needs baseline in --methods); a session is one "
                         "participant at one distance")
    cd.add_argument("--self-train-keep", type=float, default=None,
                    help="with an --adapt that self-trains: the share of each class's pseudo-labels kept, the "
                         "most confident (default 0.5, waveman.train.adapt.SELF_TRAIN_KEEP)")
    cd.add_argument("--self-train-epochs", type=int, default=None,
                    help="with an --adapt that self-trains: fine-tuning epochs per round (default 3)")
    cd.add_argument("--propagate", type=int, default=0, metavar="K",
                    help="with an --adapt mode: smooth every method's answers within each test session over its K "
                         "nearest neighbours (waveman.train.adapt.propagate; default 0, off)")
    cd.add_argument("--unlabelled-distances", type=_floats, default=[], metavar="D,D,...",
                    help="with --adapt self-pooled or co-pooled: the test folder's recordings at these distances "
                         "(e.g. 1.8,1.95,2.1,2.25,2.4) join the adaptation pool unlabelled; they are scored on "
                         "their own, never in the test groups")
    cd.add_argument("--brightness-split", type=_names, default=None, metavar="BRIGHTER,DIMMER",
                    help="tell these two gestures apart within each test session by the instances' brightness "
                         "(e.g. lift,up; waveman.evaluate.brightness), when scoring the saved "
                         "answers")
    cd.add_argument("--members", type=int, default=1, metavar="M",
                    help="answer each seed with an ensemble of M models per method, the mean of their probabilities "
                         "(seeds s, s+1000, ...; default 1)")
    cd.add_argument("--workers", type=int, default=None,
                    help="jobs trained at once, in a process pool (default: CPU count); the results do not depend on it")
    cd.add_argument("--out", required=True)
    cd.add_argument("--docs", default=None, help="also write this Markdown page (docs/results.md section)")
    cd.set_defaults(func=_cross_distance)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _command() -> str:
    return "waveman " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv and "waveman" in sys.argv[0] \
        else " ".join(shlex.quote(a) for a in sys.argv)


def _cross_position(args) -> int:
    from .run import cross_position

    if args.seeds < 1:
        raise ValueError("--seeds must be >= 1")
    cross_position(args.data, args.out, seeds=list(range(args.seeds)), preset=args.preset,
                   tables=_names(args.tables), executor=args.executor, workers=args.workers,
                   ray_address=args.ray_address, epochs=args.epochs, figures=not args.no_figures,
                   docs=args.docs, command=_command(), enhancer_iterations=args.enhancer_iterations)
    print(f"wrote {args.out}/results.json and {args.out}/report.md")
    return 0


def _cross_distance(args) -> int:
    from .crossdistance import cross_distance

    if args.seeds < 1:
        raise ValueError("--seeds must be >= 1")
    cross_distance(args.train_data, args.test_data, args.out, train_distances=args.train_distances,
                   test_distances=args.test_distances, holdout_users=args.holdout_users,
                   leave_one_distance_out=args.leave_one_distance_out, methods=args.methods,
                   seeds=list(range(args.seeds)), preset=args.preset, epochs=args.epochs, docs=args.docs,
                   command=_command(), enhancer_iterations=args.enhancer_iterations,
                   training=args.training, adapt=args.adapt, keep_trailing=args.keep_trailing,
                   aligned_channels=args.aligned_channels,
                   self_train={"self_train_keep": args.self_train_keep, "self_train_epochs": args.self_train_epochs},
                   propagate=args.propagate, members=args.members, augment_keep=args.augment_keep,
                   unlabelled_distances=args.unlabelled_distances, brightness_split=args.brightness_split,
                   far_views=args.far_views, yaw_views=args.yaw_views,
                   workers=(os.cpu_count() or 1) if args.workers is None else args.workers)
    print(f"wrote {args.out}/results.json and {args.out}/report.md")
    return 0
