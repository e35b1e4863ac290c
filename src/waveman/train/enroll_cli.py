"""``waveman enroll --model BUNDLE --data PERSON.h5 --out PERSONAL.wvm``: a bundle recalibrated for one person."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..io.dataset import DatasetError, open_dataset
from ..labels import NONE
from ..pipeline import Pipeline
from .enroll import ENROLL_L2, ENROLL_MIN_REPS, EnrolmentError, check_enrolment, enroll


def register(subparsers) -> None:
    p = subparsers.add_parser("enroll", help="recalibrate a model bundle's answers for one new person",
                              description="Fit a recalibration of the bundle's answers (p' = softmax(W log p + b), "
                                          "shrunk towards the identity) on a few labelled repetitions of every "
                                          "gesture by one person, and write a personal bundle served like any "
                                          "other. The data is a WaveMan dataset (waveman collect or waveman "
                                          "import) of that person alone: its rows of kind \"reject\" are left "
                                          "out, its participant column names the person.")
    p.add_argument("--model", required=True, metavar="BUNDLE",
                   help="the model bundle (.wvm) to enrol into (a personal one is enrolled afresh: its calibration "
                        "is replaced)")
    p.add_argument("--data", required=True, metavar="PERSON.h5", help="the person's dataset (.h5)")
    p.add_argument("--out", required=True, metavar="PERSONAL.wvm",
                   help="the personal bundle to write (.wvm); its folder must exist")
    p.add_argument("--user", default=None, metavar="U",
                   help="the person (default: the dataset's participant); the rows must be of this participant")
    p.add_argument("--min-reps", type=int, default=ENROLL_MIN_REPS, metavar="N",
                   help=f"usable repetitions of every gesture of the bundle needed (default {ENROLL_MIN_REPS})")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.set_defaults(func=cmd_enroll)


def _check_out(out: Path, force: bool) -> None:
    if out.is_dir():
        raise ValueError(f"--out {out}: is a folder, not a bundle file (.wvm)")
    if not out.parent.is_dir():
        raise ValueError(f"--out {out}: its folder {out.parent} does not exist")
    if out.exists() and not force:
        raise ValueError(f"--out {out}: exists; --force replaces it")


def cmd_enroll(args: argparse.Namespace) -> int:
    out = Path(args.out)
    _check_out(out, args.force)
    ds = open_dataset(args.data)
    if "label" not in ds.meta:
        raise DatasetError(f"{args.data}: no 'label' column; enrolment needs labelled gestures")
    labels = np.asarray(ds.meta["label"]).astype(str)
    kind = np.asarray(ds.meta["kind"]).astype(str) if "kind" in ds.meta else np.full(len(labels), "gesture")
    rows = np.flatnonzero((kind != "reject") & (labels != NONE))
    participants = np.asarray(ds.meta["participant"]).astype(str)[rows] if "participant" in ds.meta else None
    pipeline = Pipeline.load(args.model)
    period = ds.radar_config.get("frame_period_s")
    if isinstance(period, (int, float)) and period > 0:
        pipeline.check_frame_period(float(period))
    user = check_enrolment(labels[rows], participants, pipeline.classes, args.min_reps, args.user)
    if user is None:
        raise EnrolmentError(f"{args.data}: no 'participant' column names the person; give --user")
    instances = [ds[int(i)].frames for i in rows]
    personal = enroll(pipeline, instances, labels[rows], user=user, min_reps=args.min_reps, l2=ENROLL_L2)
    personal.save(out)  # atomic
    e = personal.metadata["enrolment"]
    reps = ", ".join(f"{g} {n}" for g, n in e["repetitions"].items())
    unusable = f", {e['unusable']} unusable left out" if e["unusable"] else ""
    print(f"{out}: enrolled {user} ({sum(e['repetitions'].values())} repetitions: {reps}{unusable}); accuracy on "
          f"the enrolment rows {100 * e['accuracy_before']:.1f} % -> {100 * e['accuracy_after']:.1f} %")
    return 0
