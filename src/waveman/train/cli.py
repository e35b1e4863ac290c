"""``waveman train`` and ``waveman export``."""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import logging
import shutil
import sys
import warnings
from pathlib import Path

import numpy as np
import torch

from ..features.featurize import extract_features
from ..io.dataset import merge_datasets, open_dataset
from ..labels import NONE
from ..methods import METHODS, radar_spec
from ..pipeline import Pipeline
from ..progress import add_quiet_argument, drawing
from .adapt import ONLINE_ANCHORS
from .config import PRESETS, REAL_RECIPE, TrainConfig
from .fit import fit, git_revision

log = logging.getLogger(__name__)


def _positions(text: str | None) -> list[str] | None:
    if text is None:
        return None
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ValueError("--train-positions: give at least one position, e.g. P1,P3,P5")
    return items


def register(subparsers) -> None:
    p = subparsers.add_parser("train", help="train a gesture recogniser (or a baseline) on a dataset",
                              description="Train on the samples of --train-positions, evaluate on the other "
                                          "positions, write runs/NAME/{config.json,checkpoint.pt,metrics.json,"
                                          "predictions.npz,model.wvm}. Rerunning the same command resumes.")
    p.add_argument("--data", required=True, action="append",
                   help="dataset .h5 (waveman simulate / import / collect); give it again to train on several "
                        "files of one radar (e.g. a simulated twin and recordings), joined on their common columns")
    p.add_argument("--train-positions", help="comma-separated positions to train on (default: all); positions of "
                                             "reject motions only (mHomeGes dailyRandom) are always trained on "
                                             "unless --test-positions names them")
    p.add_argument("--test-positions", help="comma-separated positions to evaluate on (default: all other "
                                            "positions; with no other position, nothing)")
    p.add_argument("--recipe", choices=("auto", "method", "real"), default="auto",
                   help="real: the adopted real-data recipe as served (method alignment, channels DT,XT,YT,ZT,ST "
                        "with the session-referenced SNR, augmented, session statistics kept online: serve it with "
                        "--adapt online); method: the method's own training; auto (default): real for an IWR1443 "
                        "dataset (recordings or its twin) with no --method given, method otherwise")
    p.add_argument("--method", default=None, choices=tuple(METHODS),
                   help="a registered method (waveman.methods; default ours, or the recipe's)")
    p.add_argument("--enhance", action=argparse.BooleanOptionalAction, default=None,
                   help="train and apply the spectrogram enhancer (default: on for ours)")
    p.add_argument("--attention", choices=("none", "se", "dbca"), default=None,
                   help="GestureNet channel attention (default: dbca for ours, none for baseline)")
    p.add_argument("--align", choices=("paper", "rigid", "none"), default=None, help="alignment method override")
    p.add_argument("--out", required=True, help="run folder, e.g. runs/NAME")
    p.add_argument("--preset", choices=tuple(PRESETS), default="paper",
                   help="training schedule: paper (the paper's 70 epochs) or quick (a few epochs: tests, CI)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto", help="auto | cpu | cuda[:N]")
    p.add_argument("--epochs", type=int, default=None, help="override the preset's epochs (paper: 70)")
    p.add_argument("--threshold", type=float, default=None, help="confidence below which the answer is 'none'")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads (default 1: reproducible, leaves cores to the radar)")
    p.add_argument("--cache-dir", default=None, help="cache featurised datasets here (default: beside --out)")
    p.add_argument("--anchors", type=int, default=ONLINE_ANCHORS,
                   help=f"--recipe real: labelled training rows the bundle keeps for the runtime's self-training "
                        f"(default {ONLINE_ANCHORS}, about 10 kB each); 0 serves without self-training")
    add_quiet_argument(p)
    p.add_argument("--publish", metavar="PATH.wvm", default=None,
                   help="also copy the bundle to PATH and write PATH's .provenance.json (command, dataset hash, "
                        "seed, scores); `make model` uses it for waveman/assets/default.wvm")
    p.set_defaults(func=_train)

    e = subparsers.add_parser("export", help="export a model bundle (enhancer + classifier) to ONNX")
    e.add_argument("bundle", help="model .wvm")
    e.add_argument("--onnx", required=True, help="output .onnx path")
    e.add_argument("--check", action=argparse.BooleanOptionalAction, default=True,
                   help="verify onnxruntime agrees with torch within 1e-4 (default on)")
    e.set_defaults(func=_export)


def _train(args) -> int:
    if args.anchors < 0:
        raise ValueError(f"--anchors: give a number of rows >= 0, got {args.anchors}")
    out = Path(args.out)
    data = args.data[0]
    if len(args.data) > 1:  # one file of every sample, so features, enhancer and provenance see one dataset
        out.mkdir(parents=True, exist_ok=True)
        data = merge_datasets(out / "data.h5", args.data, attrs={"sources": [str(d) for d in args.data]},
                              common_columns=True)
    ds = open_dataset(data)
    if "position" not in ds.meta:
        raise ValueError(f"{data}: no 'position' column; cannot split by position")
    pos = np.asarray([str(v) for v in ds.meta["position"]])
    have = sorted(set(str(p) for p in pos))
    train_pos = _positions(args.train_positions) or have
    unknown = [p for p in train_pos if p not in have]
    if unknown:
        raise ValueError(f"--train-positions: {unknown} not in the dataset (it has {have})")
    test_pos = _positions(args.test_positions)
    unknown = [p for p in test_pos or [] if p not in have]
    if unknown:
        raise ValueError(f"--test-positions: {unknown} not in the dataset (it has {have})")
    # reject motions recorded at no gesture position (mHomeGes dailyRandom/) belong to no distance: they
    # train the reject class whatever --train-positions says, unless --test-positions names them
    train_pos += [p for p in reject_only_positions(ds.meta) if p not in train_pos and p not in (test_pos or [])]
    test_pos = test_pos or [str(p) for p in have if p not in train_pos]
    tr = np.flatnonzero(np.isin(pos, train_pos))
    te = np.flatnonzero(np.isin(pos, test_pos)) if test_pos else None
    radar = ds.radar_config.get("name")
    recipe = args.recipe if args.recipe != "auto" else \
        "real" if radar == "iwr1443" and args.method is None else "method"
    real = REAL_RECIPE if recipe == "real" else {"method": "ours", "channels": None, "train": {}}
    name = args.method or real["method"]
    overrides = {"epochs": args.epochs, "seed": args.seed, "attention": args.attention, "enhance": args.enhance,
                 "align_method": args.align, "confidence_threshold": args.threshold}
    cfg = TrainConfig.for_method(name, **{**PRESETS[args.preset]["train"], **real["train"], **overrides})
    cache = Path(args.cache_dir) if args.cache_dir else out.parent / ".features"
    progress = drawing(not args.quiet)
    # the input spec follows the radar the data came from (the IWR1443 twin and recordings have their own windows)
    spec = radar_spec(cfg.method, radar, cfg.align_method, real["channels"])
    feats = extract_features(ds, spec, cache_dir=cache, progress=progress)
    res = fit(feats, tr, method=name, test_idx=te, train_config=cfg, preset=args.preset, device=args.device,
              out_dir=out, progress=progress, num_threads=args.threads, dataset=ds, sessions=sessions(ds.meta),
              anchors=args.anchors)
    m = res.metrics
    print(f"trained {name} ({recipe} recipe) on {train_pos} ({m['num_train']} samples) in {m['train_seconds']:.1f} s "
          f"({m['train_samples_per_s']:.0f} samples/s); final train accuracy {m['final_train_acc']:.3f}")
    if te is not None:
        per = ", ".join(f"{k} {v:.3f}" for k, v in m.get("per_position", {}).items())
        print(f"test accuracy {m['accuracy']:.3f} on {test_pos}: {per}")
    print(f"wrote {out / 'model.wvm'}")
    if args.publish:
        _publish(out / "model.wvm", Path(args.publish), res, args)
    return 0


def reject_only_positions(meta: dict) -> list[str]:
    """The positions of the dataset that hold reject motions only (label ``none``)."""
    pos = np.asarray(meta["position"]).astype(str)
    label = np.asarray(meta["label"]).astype(str)
    return sorted(str(p) for p in set(pos) if np.all(label[pos == p] == NONE))


def sessions(meta: dict) -> np.ndarray:
    """The session of every row: one person at one place, ``participant@position`` (the position
    alone for a dataset without participants)."""
    pos = np.asarray(meta["position"]).astype(str)
    if "participant" not in meta:
        return pos.astype(object)
    return np.asarray([f"{u}@{p}" for u, p in zip(np.asarray(meta["participant"]).astype(str), pos)], dtype=object)


def _publish(bundle: Path, dest: Path, res, args) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(bundle, dest)
    scores = {k: v for k, v in res.metrics.items() if isinstance(v, (int, float, dict))}
    prov = {"command": "waveman " + " ".join(sys.argv[1:]) if sys.argv and "train" in sys.argv else "waveman train",
            "dataset": res.data_source, "seed": res.config.seed, "method": res.config.method,
            "train": res.config.to_dict(), "classes": res.classes, "scores": scores, "git_revision": git_revision(),
            "torch": torch.__version__, "created_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M"),
            "bundle_sha256": hashlib.sha256(dest.read_bytes()).hexdigest(), "bundle_bytes": dest.stat().st_size}
    prov_path = dest.with_suffix(".provenance.json")
    prov_path.write_text(json.dumps(prov, indent=2, default=str) + "\n")
    print(f"published {dest} ({dest.stat().st_size / 1e6:.2f} MB) and {prov_path}")


def _export(args) -> int:
    dest = Path(args.onnx)
    if dest.is_dir():
        raise ValueError(f"--onnx {dest}: is a folder; give the .onnx file to write")
    pipe = Pipeline.load(args.bundle)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's tracing chatter
        pipe.export_onnx(dest)
    size = Path(args.onnx).stat().st_size
    print(f"wrote {args.onnx} ({size / 1e6:.2f} MB; input {pipe.spec.shape}, classes {pipe.classes})")
    if args.check:
        onnx_pipe = Pipeline.load(args.bundle, backend="onnx", onnx_path=args.onnx)
        x = np.random.default_rng(0).random((8, *pipe.spec.shape), dtype=np.float32)
        diff = float(np.abs(pipe.probabilities(x) - onnx_pipe.probabilities(x)).max())
        print(f"onnxruntime vs torch: max |dp| = {diff:.2e}")
        if diff > 1e-4:
            print("error: ONNX and torch outputs differ by more than 1e-4", file=sys.stderr)
            return 1
    return 0
