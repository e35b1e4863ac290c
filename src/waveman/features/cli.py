"""`waveman features`: spectrogram figures, manifold, consistency metrics and alignment accuracy
of a dataset."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..configio import read_toml
from ..io.dataset import open_dataset
from ..io.mhomeges import load_samples
from ..progress import add_quiet_argument, drawing
from .align import AlignConfig
from .figures import manifold, spectrogram_panels
from .report import (SampleSet, channel_triples, compute, logistic_accuracy, manifold_embeddings, select, summarise,
                     sweep)
from .report_md import markdown, sweep_markdown
from .spectrogram import FeatureConfig


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "features", help="spectrograms raw vs aligned: figures, consistency metrics, user-position error",
        description="Reads a gesture dataset, aligns every selected sample, and writes fig4_spectrograms.png, "
                    "manifold.png, features.json and features.md to --out.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", help="HDF5 dataset (waveman simulate / io)")
    src.add_argument("--mhomeges", metavar="DIR",
                     help="mHomeGes folder (longGes_<d>m/<user>/point_*.csv.gz), read with waveman.io.mhomeges; "
                          "positions are the distance folders (\"1.2m\")")
    p.add_argument("--distances", default="1.2,1.35,1.5,1.65,2.55,2.7,2.85,3",
                   help="with --mhomeges: comma-separated distance folders [m] (default: all but 1.8-2.4 m, "
                        "whose labels the data's README doubts)")
    p.add_argument("--users", default=None, help="with --mhomeges: comma-separated users (default: all)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--method", default="paper", choices=("paper", "rigid", "none"), help="alignment method")
    p.add_argument("--gesture", default=None, help="gesture of the spectrogram figure (default: the first)")
    p.add_argument("--channels", default=None,
                   help="comma-separated recognition channels (default: FeatureConfig's)")
    p.add_argument("--max-per-group", type=int, default=40, help="samples per (gesture, position), default 40")
    p.add_argument("--train", default=None,
                   help="comma-separated training positions of the channel check; the first is the reference "
                        "of the correlations (default P1; with --mhomeges 1.2m,1.35m,1.5m,1.65m)")
    p.add_argument("--select-channels", action="store_true",
                   help="also rank every channel triple by nearest-centroid unseen-position accuracy")
    p.add_argument("--sweep", action="store_true",
                   help="also vary each AlignConfig parameter around the defaults (user-position error, accuracy)")
    p.add_argument("--align", default=None, help="TOML file with an [align] table overriding AlignConfig")
    p.add_argument("--weight", default="count", choices=("count", "amplitude"),
                   help="histogram weights of the measured spectrograms (FeatureConfig.weight)")
    p.add_argument("--no-figures", action="store_true", help="numbers only")
    add_quiet_argument(p)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    progress = drawing(not args.quiet)
    if args.max_per_group < 1:
        raise ValueError("--max-per-group: must be >= 1")
    align_cfg = AlignConfig.from_dict(read_toml(args.align).get("align", {})) if args.align else AlignConfig()
    channels = tuple(args.channels.split(",")) if args.channels else FeatureConfig().channels
    FeatureConfig(channels=channels)  # validates the names
    if args.mhomeges:
        distances = [float(d) for d in args.distances.split(",")]
        users = args.users.split(",") if args.users else None
        ds = SampleSet(load_samples(args.mhomeges, distances=distances, users=users, progress=progress),
                       {"mhomeges": str(args.mhomeges), "distances": distances, "users": users})
        source, name = ds.description, f"mHomeGes {args.mhomeges}"
        train = tuple(args.train.split(",")) if args.train else ("1.2m", "1.35m", "1.5m", "1.65m")
    else:
        ds = open_dataset(args.data)
        source, name = {"path": str(args.data), "sha256": ds.sha256()}, str(args.data)
        train = tuple(args.train.split(",")) if args.train else ("P1",)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = select(ds.meta, args.max_per_group, args.seed)
    present = set(ds.meta["position"][rows].astype(str))
    missing = [p for p in train if p not in present]
    if missing:
        raise ValueError(f"--train: position(s) {', '.join(missing)} not in {name} "
                         f"(it has {', '.join(sorted(present))})")
    if len(present) < 2:
        raise ValueError(f"{name}: gesture samples at one position only ({', '.join(present)}); "
                         "cross-position measurements need two or more")
    c = compute(ds, rows, align_cfg, args.method, weight=args.weight, progress=progress)
    emb = manifold_embeddings(c, channels, seed=args.seed)
    summary = summarise(c, channels, train, emb)
    summary.update({"dataset": source, "method": args.method, "weight": args.weight,
                    "align_config": align_cfg.to_dict()})
    text = markdown(summary, f"{name} (method {args.method})")
    if args.select_channels:
        ranked = channel_triples(c, "aligned", train)
        raw_ranked = {tuple(r["channels"]): r["unseen_accuracy"] for r in channel_triples(c, "raw", train)}
        for r in ranked[:5]:
            r["logistic_unseen_accuracy"] = logistic_accuracy(c.channels("aligned", r["channels"])[c.usable],
                                                              c.gesture[c.usable], c.position[c.usable], train)[0]
        summary["channel_triples"] = ranked
        text += ("\nChannel triples, nearest-centroid unseen-position accuracy (trained at " + ", ".join(train)
                 + "), best 10; logistic regression for the best 5:\n\n| channels | aligned | raw | aligned, logistic |\n"
                 "|---|---|---|---|\n")
        for r in ranked[:10]:
            lr = r.get("logistic_unseen_accuracy")
            text += (f"| {'/'.join(r['channels'])} | {100 * r['unseen_accuracy']:.1f}% | "
                     f"{100 * raw_ranked[tuple(r['channels'])]:.1f}% | "
                     f"{'' if lr is None else f'{100 * lr:.1f}%'} |\n")
    if args.sweep:
        summary["sweep"] = sweep(ds, rows, align_cfg, args.method, channels, train, progress=progress)
        text += "\nAlignConfig sweep (one parameter at a time, medians over positions):\n\n" + sweep_markdown(summary["sweep"])
    if not args.no_figures:
        gesture = args.gesture or sorted(set(c.gesture))[0]
        spectrogram_panels(c, gesture, channels, out / "fig4_spectrograms.png")
        manifold(c, channels, emb, summary["metrics_manifold"], out / "manifold.png")
    (out / "features.json").write_text(json.dumps(summary, indent=1))
    (out / "features.md").write_text(text)
    print(text)
    return 0
