"""The recordings of a cross-distance run: one WaveMan dataset, its fixed splits and the input spec
of each method on IWR1443 clouds.

Splits (fixed, independent of the seed):

- train: the train folder's recordings at the training distances by participants not held out,
  except every :data:`HELD_OUT_FOLD`-th repetition;
- test: the test folder's recordings at the test distances (grouped into participants seen in
  training and participants never trained on), plus the held-out repetitions at the training
  distances (the same-distance reference).

The last segment of every file (the volunteer stopping the recording) is left out
(:func:`waveman.io.mhomeges.recording_samples`).
"""

from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Sequence

import numpy as np

from ...features.spec import FeatureSpec
from ...io import mhomeges as mh
from ...io.dataset import write_dataset
from ...methods import method
from ...radar.config import RadarConfig
from ..config import CrossDistanceConfig

#: Every HELD_OUT_FOLD-th repetition at a training distance is kept out of training.
HELD_OUT_FOLD = 5


def key(d: float) -> str:
    """A distance as it names a session, a column or a result key (``2.55``, ``3``)."""
    return f"{d:g}"


def mhomeges_spec(name: str, aligned_channels: Sequence[str]) -> FeatureSpec:
    """The FeatureSpec of method ``name`` adapted to the IWR1443 recordings (the shapes of the
    simulated-data spec, so the same models apply).

    - Aligned methods: the spectrogram channels ``aligned_channels``; raw methods keep their own.
    - Doppler window +-5.7 m/s: the demo quantises Doppler in 0.356 m/s steps up to about +-5 m/s,
      so 32 bins of 0.356 m/s hold one quantisation level each (+-2.5 m/s would cut arm swings
      and leave every other bin empty).
    - x/z windows +-0.8 m about the centre: arm gestures at these distances span about +-0.6 m
      and the far-range angular noise widens them.
    - An SNR-time channel (``ST``) is referenced to its session (participant and distance;
      ``FeatureConfig.snr_reference``): its level differs by several dB between participants at
      one distance.
    - DBSCAN eps 0.3 m, 4 samples: at 2.55-3 m the arm gives about 14 points per frame after
      cleaning, half of the near-range density, and 0.15 m splits it into fragments.
    """
    base = method(name).spec()
    al = replace(base.align, dbscan_eps_m=0.3, dbscan_min_samples=4, reference_distance_m=1.5)
    f = base.features
    if base.align_method != "none":
        f = replace(f, channels=tuple(aligned_channels), velocity_mps=(-5.7, 5.7), x_m=(-0.8, 0.8), z_m=(-0.8, 0.8),
                    snr_reference="session" if "ST" in aligned_channels else "none",
                    range_m=(al.reference_distance_m - 0.8, al.reference_distance_m + 0.8),
                    y_m=(al.reference_distance_m - 0.8, al.reference_distance_m + 0.8))
    else:
        f = replace(f, velocity_mps=(-5.7, 5.7))
    return replace(base, align=al, features=f)


def check_folders(cfg: CrossDistanceConfig) -> tuple[list[str], list[str]]:
    """(the trained gestures, the reader's one-line warnings) of the resolved ``cfg``'s folders; a
    ValueError before any featurising when they cannot run the protocol."""
    train_root, test_root = Path(cfg.data), Path(cfg.test_data)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tr_recs = [r for r in mh.scan(train_root) if round(r.distance_m, 3) in np.round(cfg.train_distances, 3)]
        te_recs = [r for r in mh.scan(test_root) if round(r.distance_m, 3) in np.round(cfg.test_distances, 3)]
    skipped = list(dict.fromkeys(str(w.message) for w in caught))  # one line per folder
    if not tr_recs:
        raise ValueError(f"{train_root}: no recordings at the training distances {list(cfg.train_distances)}")
    if not te_recs:
        raise ValueError(f"{test_root}: no recordings at the test distances {list(cfg.test_distances)}")
    known = sorted({r.gesture for r in tr_recs})
    unknown = sorted({r.gesture for r in te_recs} - set(known))
    if unknown:
        raise ValueError(f"{test_root}: gesture(s) {unknown} are not in the training recordings {known}; "
                         "the model cannot know them")
    users = {r.user for r in tr_recs} | {r.user for r in te_recs}
    bad = [u for u in cfg.holdout_users if u not in users]
    if bad:
        raise ValueError(f"holdout_users: {bad} appear in neither folder")
    return known, skipped


def build_dataset(cfg: CrossDistanceConfig, out: Path, progress: bool = True) -> Path:
    """One dataset of the recordings the resolved ``cfg`` needs, with a ``folder`` column (train /
    test / both), cached in ``out/data`` under a name that hashes the folders and distances."""
    train_root, test_root = Path(cfg.data), Path(cfg.test_data)
    same = train_root.resolve() == test_root.resolve()
    tag = json.dumps([str(train_root.resolve()), str(test_root.resolve()), sorted(cfg.train_distances),
                      sorted(cfg.test_distances), "drop_trailing"])
    path = out / "data" / f"mhomeges-{hashlib.sha256(tag.encode()).hexdigest()[:12]}.h5"
    if path.exists():
        return path
    if same:
        groups = [(train_root, sorted(set(cfg.train_distances) | set(cfg.test_distances)), "both")]
    else:
        groups = [(train_root, cfg.train_distances, "train"), (test_root, cfg.test_distances, "test")]
    parts = []
    for root, dists, name in groups:
        samples = mh.load_samples(root, distances=dists, drop_trailing=True, progress=progress)
        for s in samples:
            s.meta["folder"] = name
        parts += samples
    return write_dataset(path, parts, radar_config=RadarConfig.preset("iwr1443").to_dict(),
                         attrs={"source": "mHomeGes", "train_root": str(train_root), "test_root": str(test_root)})


def splits(meta: dict[str, np.ndarray], train_distances: Sequence[float], test_distances: Sequence[float],
           holdout_users: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """(train rows, test rows) as described in the module docstring."""
    d = np.round(np.asarray(meta["distance_m"], float), 3)
    folder = np.asarray(meta["folder"]).astype(str)
    user = np.asarray(meta["participant"]).astype(str)
    rep = np.asarray(meta["repetition"]).astype(np.int64)
    held_user = np.isin(user, [f"U{str(u).lstrip('Uu')}" for u in holdout_users])
    in_train = np.isin(folder, ["train", "both"]) & np.isin(d, np.round(train_distances, 3))
    in_test = np.isin(folder, ["test", "both"]) & np.isin(d, np.round(test_distances, 3))
    held_rep = rep % HELD_OUT_FOLD == 0
    tr = in_train & ~held_user & ~held_rep & ~in_test
    te = (in_test & ~tr) | (in_train & ~tr & ~in_test)
    return np.flatnonzero(tr), np.flatnonzero(te)


def sessions(meta: dict[str, np.ndarray]) -> np.ndarray:
    """The recording session of every row: participant and distance (one folder of mHomeGes)."""
    d = np.round(np.asarray(meta["distance_m"], float), 3)
    return np.asarray([f"{u}@{key(v)}m" for u, v in zip(np.asarray(meta["participant"]).astype(str), d)],
                      dtype=object)
