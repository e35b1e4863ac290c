"""``waveman import mhomeges DIR --out FILE.h5``: recordings of another tool become a WaveMan dataset."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from collections import Counter

import numpy as np

from ..progress import add_quiet_argument, drawing
from ..radar.pointcloud import PointCloud
from ..runtime.segment import GestureSegmenter, SegmentConfig, served_segments
from .dataset import open_dataset
from .sources import open_source
from .mhomeges import (DAILY_FOLDER, FRAME_PERIOD_S, Recording, check_out_path, convert, read_recording,
                       split_repetitions)


def register(subparsers) -> None:
    p = subparsers.add_parser("import", help="convert recordings of another tool into a WaveMan dataset (.h5)",
                              description="Convert recordings into one WaveMan HDF5 dataset.")
    sub = p.add_subparsers(dest="format", metavar="FORMAT", required=True)
    m = sub.add_parser("mhomeges", help="the mHomeGes point clouds (TI IWR1443)",
                       description="Read longGes_<d>m/<user>/point_<user>_<d>m_<gesture>.csv[.gz] under DIR and cut "
                                   "each file into the segments `waveman serve --segment mhomeges` gives the model: "
                                   "those that overlap exactly one repetition (cut at pauses), the file's last segment "
                                   "(the walk to stop the recording) left out. Positions are the distance folders "
                                   "(\"1.2m\"), participants \"U<user>\", labels the files' gesture names, the radar the "
                                   "iwr1443 preset; frame times are kept. The served segments of "
                                   f"{DAILY_FOLDER}/point_<user>_*.csv[.gz] (over-long ones left out) become reject "
                                   f"motions (kind \"reject\", label \"none\", position \"{DAILY_FOLDER}\"). "
                                   "Files with a misspelt gesture name are skipped and counted.")
    m.add_argument("dir", metavar="DIR", help="the mHomeGes folder")
    m.add_argument("--out", required=True, help="the dataset file to write (.h5); its folder must exist")
    m.add_argument("--distances", default=None,
                   help="comma-separated distance folders, \"1.2m\" or \"1.2\" (default: all)")
    m.add_argument("--users", default=None, help="comma-separated participants, \"U804\" or \"804\" (default: all); "
                                                 "they select the daily-motion files too")
    m.add_argument("--no-reject", action="store_true", help=f"leave out the reject motions of {DAILY_FOLDER}/")
    m.add_argument("--force", action="store_true", help="replace an existing --out")
    add_quiet_argument(m)
    m.set_defaults(func=cmd_mhomeges)


def _distances(text: str | None) -> list[float] | None:
    if text is None:
        return None
    out = []
    for word in text.split(","):
        try:
            out.append(float(word.strip().removesuffix("m")))
        except ValueError:
            raise ValueError(f"--distances: {word!r} is not a distance like 1.2m") from None
    return out


class ServedCut:
    """Cuts a recording into the segments ``waveman serve --source mhomeges:FILE --segment mhomeges``
    classifies, so the model trains on what it will be given. A daily-motion file gives all of them
    (reject motions). A gesture file gives those that overlap exactly one of its repetitions (cut at
    gaps) other than the last segment: the segments whose decision the stream scoring
    (``waveman evaluate recordings --mode stream``) counts for a repetition."""

    name = "runtime segmenter (mhomeges preset)"

    def __call__(self, rec: Recording) -> list[list[PointCloud]]:
        return [frames for _, frames in self.repetitions(rec)]

    def repetitions(self, rec: Recording) -> list[tuple[int | None, list[PointCloud]]]:
        """(repetition index, frames) of every kept segment, in stream order; the index is None for
        a daily-motion file."""
        with open_source(f"mhomeges:{rec.path}", realtime=False) as src:
            segments = served_segments(src.frames_with_truth(),
                                       GestureSegmenter(SegmentConfig.preset("mhomeges"), src.frame_period_s))
        # the recording's frame times (frame number x period), as every imported sample keeps them
        segments = [[dataclasses.replace(f, timestamp=f.frame_index * FRAME_PERIOD_S) for f in seg]
                    for seg in segments]
        if rec.kind == "reject":
            return [(None, seg) for seg in segments]
        reps = [(r[0].frame_index, r[-1].frame_index) for r in split_repetitions(read_recording(rec.path))[:-1]]
        out = []
        for seg in segments:
            hit = [i for i, (a, b) in enumerate(reps) if a <= seg[-1].frame_index and b >= seg[0].frame_index]
            if len(hit) == 1:
                out.append((hit[0], seg))
        return out


def cmd_mhomeges(args: argparse.Namespace) -> int:
    distances = _distances(args.distances)
    users = None if args.users is None else [u for u in args.users.split(",") if u.strip()]
    check_out_path(args.out, overwrite=args.force)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = convert(args.dir, args.out, distances=distances, users=users, reject=not args.no_reject,
                      progress=drawing(not args.quiet), overwrite=args.force, cut=ServedCut())
    name = getattr(args, "command_name", "import mhomeges")
    for w in caught:  # the reader's count of skipped files: one line each, not Python's two
        print(f"waveman {name}: warning: {' '.join(str(w.message).split())}", file=sys.stderr)
    ds = open_dataset(out, in_memory=False)
    kinds = Counter(np.asarray(ds.meta["kind"]).tolist())
    print(f"{out}: {kinds.get('gesture', 0)} gesture and {kinds.get('reject', 0)} reject samples of "
          f"{len(set(ds.meta['participant']))} participants at {len(set(ds.meta['position']))} positions")
    return 0
