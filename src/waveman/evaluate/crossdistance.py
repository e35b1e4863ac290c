"""Cross-distance evaluation on real recordings (mHomeGes): train near, test far.

The recordings of the two folders are read with :mod:`waveman.io.mhomeges` into one WaveMan
dataset (``out/data/*.h5``) and featurised with the project's own alignment and spectrograms
(:mod:`waveman.train.data`); every model is trained with
:func:`waveman.train.classifier.fit`, and every number is scored from its saved predictions.
The last segment of every file (the volunteer stopping the recording) is left out unless
``keep_trailing``.

Splits (fixed, independent of the seed):

- train: the train folder's recordings at ``train_distances`` by participants not in
  ``holdout_users``, except every 5th repetition;
- test: the test folder's recordings at ``test_distances`` (grouped into participants seen in
  training and participants never trained on), plus the held-out repetitions at the training
  distances (``near_heldout``: the same-distance reference);
- unlabelled (``unlabelled_distances``, off by default): the test folder's recordings at these
  distances, every participant and repetition, join the test rows that the pooled adaptation reads
  (``adapt="self-pooled"`` or ``"co-pooled"``) but are scored in none of the groups above, only in
  their own (``unlabelled``). Their labels are never read: they are the recordings a radar makes of
  the same people between the training and the test distances, the intermediate domains of
  gradual domain adaptation (Kumar et al., "Understanding self-training for gradual domain
  adaptation", ICML 2020).

``leave_one_distance_out``: for each distance of ``test_distances``, train on every other
distance of the train folder and test on that one.

``methods``: any variant of the cross-position protocol (:data:`waveman.evaluate.protocol.VARIANTS`):
``ours`` and ``baseline``, the Table III ablation rows (``alignment``, ``alignment+enhancement``,
``attention``) and the Table IV methods. A variant trains with its base method's IWR1443 spec
(:func:`mhomeges_spec`) and its own attention / enhancer switches.

``results.json``: ``methods.<name>`` holds ``test_mean``/``test_std`` and ``per_distance`` (all
test-distance rows), the groups ``seen_participants``, ``held_out_participants``,
``near_heldout`` and ``near_held_out_participants`` (each with its own ``test_mean``,
``per_distance``, ``participants``), ``per_participant`` and ``confusions`` (:func:`score`), and
``per_seed``; ``fusion.<aligned>+<raw>`` the same blocks for the late fusion of two methods of the
run (:func:`fuse`); beside them ``seeds``, ``dataset`` (path, sha256), ``training``, ``adapt``,
``train_options``, ``keep_trailing``, ``aligned_channels``, ``self_train`` (the self-training
options given), ``propagate``, ``members``, ``augment_keep``, ``unlabelled_distances``,
``far_views_db`` and ``yaw_views_deg``; a method block holds ``unlabelled`` where there are
unlabelled rows. Accuracies are fractions in [0, 1].

``members`` > 1: each method's answer for a seed is that of an ensemble (Lakshminarayanan et al.,
"Simple and scalable predictive uncertainty estimation using deep ensembles", NeurIPS 2017): the
mean of the probabilities of ``members`` models trained alike with the seeds
``seed + MEMBER_SEED_STRIDE * k`` (:func:`member_seed`; member 0 is the seed's single model, so
its saved job is reused), each co-trained with the baseline's member of the same seed
(:func:`answers`).
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..features.align import AlignConfig
from ..features.spectrogram import FeatureConfig

HELD_OUT_FOLD = 5
CONFUSIONS = 6  # the most frequent confusions a report lists

#: ``training="augmented"``: TrainConfig options per method on top of the preset (methods not
#: listed train plainly). Only the aligned pipeline is augmented: its spectrogram windows are
#: centred on the gesture, so a scale about the window centre is a scale about the gesture centre
#: (the baseline's room-scale raw windows are not). Options: :class:`waveman.train.augment.AugmentConfig`.
#: These are the best of the augmentations tried by leave-one-training-participant-out accuracy
#: at the training distances (mean over the 4 training participants, 30 epochs, seed 0): 85.5 %
#: against 85.4 % for plain training, a tie within the fold-to-fold noise, so the default stays
#: ``training="plain"``. Measured afterwards on the held-out participants 813/816 (not used to
#: choose; 70 epochs, seeds 0-2): far distances 58.6 +- 0.9 % augmented against 55.3 +- 0.8 % plain.
MHOMEGES_TRAIN: dict[str, dict[str, Any]] = {
    "ours": {"augment": {"scale": 0.2, "speed": 0.2, "time_stretch": 0.2, "time_shift": 0.1, "offset_m": 0.05,
                         "keep": [0.4, 1.0]}},
}
TRAININGS = ("augmented", "plain")
#: ``members`` > 1: member k of seed s trains with seed ``s + MEMBER_SEED_STRIDE * k``.
MEMBER_SEED_STRIDE = 1000
#: The TrainConfig fields a run takes as ``self_train`` options (with an ``adapt`` that self-trains).
SELF_TRAIN_OPTIONS = ("self_train_keep", "self_train_epochs")
#: The participants docs/mhomeges.md holds out (its section ``cross_distance_holdout``); runs that hold
#: out others write ``cross_distance_holdout-806-810``.
HOLDOUT_USERS = ("813", "816")
#: The issue's near (training) and far (test) distances [m], the defaults of :func:`cross_distance`.
TRAIN_DISTANCES = (1.2, 1.35, 1.5, 1.65)
TEST_DISTANCES = (2.55, 2.7, 2.85, 3.0)
#: The aligned methods' spectrogram channels on these recordings (``aligned_channels``): the
#: simulated-data channels (Doppler, x, z against time) and the depth track YT of the aligned cloud.
#: Doppler gives the radial speed of the hand, not where along the view axis it is. Depth is
#: measured in range bins of the same size at every distance, while the angular resolution that
#: gives x and z widens in metres with range (docs/mhomeges.md, "The depth channel").
ALIGNED_CHANNELS = ("DT", "XT", "YT", "ZT")


def variant(name: str) -> tuple[str, dict[str, Any]]:
    """(base method, its attention / enhancer switches) of a protocol variant; ValueError names them all."""
    from .protocol import VARIANTS

    if name not in VARIANTS:
        raise ValueError(f"methods: {name!r} is not one of {list(VARIANTS)}")
    kw = dict(VARIANTS[name])
    return kw.pop("method"), kw


def is_aligned(method: str) -> bool:
    """Whether a protocol variant's features are aligned (the ``ours`` family) rather than raw."""
    from ..train.data import method_spec

    return method_spec(variant(method)[0]).align_method != "none"


def train_options(method: str, training: str = "plain", adapt: str = "none",
                  self_train: dict[str, Any] | None = None, propagate: int = 0,
                  augment_keep: Sequence[float] | None = None, far_views: Sequence[float] = (),
                  yaw_views: Sequence[float] = ()) -> dict[str, Any]:
    """The TrainConfig overrides the cross-distance evaluation uses for ``method`` (a protocol variant).

    ``training="augmented"`` applies the base method's :data:`MHOMEGES_TRAIN` options, so the
    aligned ablation rows are augmented like ``ours``. ``adapt`` other than ``"none"``: every method
    is tested with the unsupervised per-session adaptation of :mod:`waveman.train.adapt` (a session =
    one participant at one distance; ``"self"`` and ``"self-pooled"`` add self-training on the
    sessions' own answers; ``"co-pooled"``: the aligned methods co-train with ``baseline``'s answers,
    ``baseline`` and the other raw methods self-train pooled). ``self_train``: the TrainConfig
    :data:`SELF_TRAIN_OPTIONS` for every method, with an ``adapt`` that self-trains. ``propagate``: every
    method's answers smoothed over each test session's ``propagate`` nearest neighbours
    (``TrainConfig.propagate_k``, the teacher's too); it needs an ``adapt`` other than ``"none"``.
    ``augment_keep`` (low, high): with ``training="augmented"``, the range of the point-dropout keep
    probability of the augmented methods instead of :data:`MHOMEGES_TRAIN`'s (how sparse a cloud
    the training shows, :class:`waveman.train.augment.AugmentConfig`). ``far_views`` (dB): with
    ``training="augmented"``, the augmented methods also train on their instances as the radar would see
    them farther away, every reflection that many dB weaker (``TrainConfig.far_views_db``). ``yaw_views``
    (degrees): the same with the instances turned by plus and minus each angle about their vertical axis
    (``TrainConfig.yaw_views_deg``)."""
    from ..train.adapt import ADAPT_MODES, SELF_TRAINING_MODES

    base, _ = variant(method)
    if training not in TRAININGS:
        raise ValueError(f"training: {training!r} is not one of {list(TRAININGS)}")
    if adapt not in ADAPT_MODES:
        raise ValueError(f"adapt: {adapt!r} is not one of {list(ADAPT_MODES)}")
    opts = dict(MHOMEGES_TRAIN.get(base, {})) if training == "augmented" else {}
    if augment_keep is not None:
        if training != "augmented":
            raise ValueError(f"augment_keep goes with training='augmented', not {training!r}")
        if len(augment_keep) != 2:
            raise ValueError(f"augment_keep: need (low, high), got {list(augment_keep)}")
        if "augment" in opts:  # the raw methods train plainly
            opts["augment"] = {**opts["augment"], "keep": list(augment_keep)}
    for key, views in (("far_views_db", [float(v) for v in far_views]),
                       ("yaw_views_deg", sorted({s * float(v) for v in yaw_views for s in (-1, 1)}))):
        if views and training != "augmented":
            raise ValueError(f"{key.rsplit('_', 1)[0]} goes with training='augmented', not {training!r}")
        if views and "augment" in opts:
            opts[key] = views
    if adapt == "co-pooled":  # the raw pipeline is the teacher: it self-trains on its own answers
        opts["adapt"] = "co-pooled" if is_aligned(method) else "self-pooled"
    elif adapt != "none":
        opts["adapt"] = adapt
    if self_train:
        bad = sorted(set(self_train) - set(SELF_TRAIN_OPTIONS))
        if bad:
            raise ValueError(f"self_train: unknown option(s) {bad}; allowed: {', '.join(SELF_TRAIN_OPTIONS)}")
        if adapt not in SELF_TRAINING_MODES:
            raise ValueError(f"self-training options go with --adapt {' | '.join(SELF_TRAINING_MODES)}, not {adapt!r}")
        opts.update(self_train)
    if propagate:  # TrainConfig rejects it without an adapt mode
        opts["propagate_k"] = propagate
    return opts


def sessions(meta: dict[str, np.ndarray]) -> np.ndarray:
    """The recording session of every row: participant and distance (one folder of mHomeGes)."""
    d = np.round(np.asarray(meta["distance_m"], float), 3)
    return np.asarray([f"{u}@{_key(v)}m" for u, v in zip(np.asarray(meta["participant"]).astype(str), d)], dtype=object)


def train_config(method: str, preset: str, epochs: int | None, seed: int, options: dict[str, Any]):
    """The resolved TrainConfig of one job with ``options`` on top of the training preset (what
    ``fit(preset=..., epochs=..., seed=...)`` would resolve, plus the options)."""
    from ..train.classifier import PRESETS, TrainConfig
    from .run import TRAIN_PRESET, resolve_epochs

    tp = TRAIN_PRESET[preset]
    base = {**PRESETS[tp]["train"], "epochs": resolve_epochs(preset, epochs), "seed": seed}
    return TrainConfig.for_method(method, **{**base, **options})


def mhomeges_spec(method: str, aligned_channels: Sequence[str] = ALIGNED_CHANNELS):
    """The FeatureSpec of ``method`` adapted to the IWR1443 recordings (the shapes of the
    simulated-data spec, so the same models apply).

    - Aligned methods: the spectrogram channels ``aligned_channels`` (:data:`ALIGNED_CHANNELS`);
      raw methods keep their own.
    - Doppler window +-5.7 m/s: the demo quantises Doppler in 0.356 m/s steps up to about +-5 m/s,
      so 32 bins of 0.356 m/s hold one quantisation level each (+-2.5 m/s would cut arm swings
      and leave every other bin empty).
    - x/z windows +-0.8 m about the centre: arm gestures at these distances span about +-0.6 m
      and the far-range angular noise widens them.
    - An SNR-time channel (``ST`` among ``aligned_channels``) is referenced to its session
      (participant and distance; ``FeatureConfig.snr_reference``): its level differs by several
      dB between participants at one distance (docs/mhomeges.md, "The SNR channel").
    - DBSCAN eps 0.3 m, 4 samples: at 2.55-3 m the arm gives about 14 points per frame after
      cleaning, half of the near-range density, and 0.15 m splits it into fragments.
    """
    from ..train.data import method_spec

    base = method_spec(method)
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


def _key(d: float) -> str:
    return f"{d:g}"


def build_dataset(train_root: Path, test_root: Path, train_distances: Sequence[float], test_distances: Sequence[float],
                  out: Path, progress: bool = True, keep_trailing: bool = False) -> Path:
    """One dataset of the needed recordings with a ``folder`` column (train / test / both).
    ``keep_trailing``: keep each file's last segment (:func:`waveman.io.mhomeges.recording_samples`)."""
    from ..io import mhomeges as mh
    from ..io.dataset import write_dataset
    from ..radar.config import RadarConfig

    same = train_root.resolve() == test_root.resolve()
    tag = json.dumps([str(train_root.resolve()), str(test_root.resolve()), sorted(train_distances),
                      sorted(test_distances)] + ([] if keep_trailing else ["drop_trailing"]))
    import hashlib

    path = out / "data" / f"mhomeges-{hashlib.sha256(tag.encode()).hexdigest()[:12]}.h5"
    if path.exists():
        return path
    parts = []
    if same:
        samples = mh.load_samples(train_root, distances=sorted(set(train_distances) | set(test_distances)),
                                  drop_trailing=not keep_trailing, progress=progress)
        for s in samples:
            s.meta["folder"] = "both"
        parts += samples
    else:
        for root, dists, name in ((train_root, train_distances, "train"), (test_root, test_distances, "test")):
            samples = mh.load_samples(root, distances=dists, drop_trailing=not keep_trailing, progress=progress)
            for s in samples:
                s.meta["folder"] = name
            parts += samples
    return write_dataset(path, parts, radar_config=RadarConfig.preset("iwr1443").to_dict(),
                         attrs={"source": "mHomeGes", "train_root": str(train_root), "test_root": str(test_root)})


def splits(meta: dict[str, np.ndarray], train_distances: Sequence[float], test_distances: Sequence[float],
           holdout_users: Sequence[str], unlabelled_distances: Sequence[float] = ()) -> tuple[np.ndarray, np.ndarray]:
    """(train rows, test rows) as described in the module docstring; the test rows include the
    unlabelled ones."""
    d = np.round(np.asarray(meta["distance_m"], float), 3)
    folder = np.asarray(meta["folder"]).astype(str)
    user = np.asarray(meta["participant"]).astype(str)
    rep = np.asarray(meta["repetition"]).astype(np.int64)
    held_user = np.isin(user, [f"U{str(u).lstrip('Uu')}" for u in holdout_users])
    in_train = np.isin(folder, ["train", "both"]) & np.isin(d, np.round(train_distances, 3))
    in_test = np.isin(folder, ["test", "both"]) & np.isin(d, np.round(test_distances, 3))
    held_rep = rep % HELD_OUT_FOLD == 0
    in_pool = np.isin(folder, ["test", "both"]) & np.isin(d, np.round(unlabelled_distances, 3)) & ~in_train & ~in_test
    tr = in_train & ~held_user & ~held_rep & ~in_test
    te = (in_test & ~tr) | (in_train & ~tr & ~in_test) | in_pool
    return np.flatnonzero(tr), np.flatnonzero(te)


def score(meta: dict[str, np.ndarray], pred: dict[str, np.ndarray], train_idx: np.ndarray,
          train_distances: Sequence[float], test_distances: Sequence[float]) -> dict[str, Any]:
    """Accuracies from saved predictions: all test-distance rows, per distance, per participant
    group (seen in training / never trained on) and the near held-out reference; per participant
    at the test distances, and the most frequent confusions ("true>answer": count) there of the
    participants never trained on; ``unlabelled``: the rows at neither the training nor the test
    distances (``unlabelled_distances``), where there are any."""
    idx = np.asarray(pred["index"], np.int64)
    true, answer = np.asarray(pred["true"]).astype(str), np.asarray(pred["pred"]).astype(str)
    ok = true == answer
    d = np.round(np.asarray(meta["distance_m"], float)[idx], 3)
    user = np.asarray(meta["participant"]).astype(str)
    seen_users = set(user[train_idx].tolist())
    u = user[idx]
    seen = np.isin(u, list(seen_users))
    far = np.isin(d, np.round(test_distances, 3))
    near = np.isin(d, np.round(train_distances, 3)) & ~far

    def acc(mask):
        return float(ok[mask].mean()) if mask.any() else None

    def block(mask):
        return {"test_mean": acc(mask), "num": int(mask.sum()),
                "per_distance": {_key(v): acc(mask & (d == v)) for v in sorted(set(d[mask].tolist()))},
                "participants": sorted(set(u[mask].tolist()))}

    wrong = far & ~seen & ~ok
    pairs, counts = np.unique(np.char.add(np.char.add(true[wrong], ">"), answer[wrong]), return_counts=True)
    top = np.argsort(-counts, kind="stable")[:CONFUSIONS]
    pool = ~far & ~near  # neither a training nor a test distance
    return {**({"unlabelled": block(pool)} if pool.any() else {}),
            "test_mean": acc(far), "num": int(far.sum()),
            "per_distance": {_key(v): acc(far & (d == v)) for v in sorted(set(d[far].tolist()))},
            "per_participant": {p: acc(far & (u == p)) for p in sorted(set(u[far].tolist()))},
            "confusions": {str(pairs[i]): int(counts[i]) for i in top},
            "seen_participants": block(far & seen), "held_out_participants": block(far & ~seen),
            "near_heldout": block(near & seen), "near_held_out_participants": block(near & ~seen)}


def _mean_std(vals):
    v = [x for x in vals if x is not None]
    return (float(np.mean(v)), float(np.std(v))) if v else (None, None)


def _aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean over seeds of every number of :func:`score`, std beside it."""
    def agg(blocks):
        out: dict[str, Any] = {}
        m, s = _mean_std([b["test_mean"] for b in blocks])
        out["test_mean"], out["test_std"] = m, s
        ds = sorted({k for b in blocks for k in b["per_distance"]}, key=float)
        out["per_distance"] = {k: _mean_std([b["per_distance"].get(k) for b in blocks])[0] for k in ds}
        out["per_distance_std"] = {k: _mean_std([b["per_distance"].get(k) for b in blocks])[1] for k in ds}
        out["num"] = blocks[0]["num"]
        if "participants" in blocks[0]:
            out["participants"] = blocks[0]["participants"]
        return out

    res = agg(runs)
    for g in ("seen_participants", "held_out_participants", "near_heldout", "near_held_out_participants",
              "unlabelled"):
        if g in runs[0]:
            res[g] = agg([r[g] for r in runs])
    ps = sorted({p for r in runs for p in r.get("per_participant", {})})
    res["per_participant"] = {p: _mean_std([r["per_participant"].get(p) for r in runs])[0] for p in ps}
    pairs = {k for r in runs for k in r.get("confusions", {})}
    mean_count = {k: float(np.mean([r.get("confusions", {}).get(k, 0) for r in runs])) for k in pairs}
    res["confusions"] = dict(sorted(mean_count.items(), key=lambda kv: (-kv[1], kv[0]))[:CONFUSIONS])
    res["per_seed"] = runs
    return res


def cross_distance(train_data: str | Path, test_data: str | Path, out: str | Path,
                   train_distances: Sequence[float] = TRAIN_DISTANCES,
                   test_distances: Sequence[float] = TEST_DISTANCES, holdout_users: Sequence[str] = (),
                   leave_one_distance_out: bool = False, methods: Sequence[str] = ("baseline", "ours"),
                   seeds: Sequence[int] = (0,), preset: str = "full", epochs: int | None = None,
                   docs: str | Path | None = None, command: str = "", progress: bool = True,
                   num_threads: int = 1, enhancer_iterations: int | None = None,
                   training: str = "plain", adapt: str = "none", keep_trailing: bool = False,
                   aligned_channels: Sequence[str] = ALIGNED_CHANNELS,
                   self_train: dict[str, Any] | None = None, workers: int = 1, propagate: int = 0,
                   members: int = 1, augment_keep: Sequence[float] | None = None,
                   unlabelled_distances: Sequence[float] = (),
                   brightness_split: Sequence[str] | None = None, far_views: Sequence[float] = (),
                   yaw_views: Sequence[float] = ()) -> dict[str, Any]:
    """Run (or resume) the cross-distance evaluation; writes ``out``/results.json and report.md.

    ``training``: ``"plain"`` (default) trains with the preset alone, ``"augmented"`` each method
    with its :data:`MHOMEGES_TRAIN` options on top. ``adapt``: ``"session"``, ``"self"``, ``"self-pooled"``
    or ``"co-pooled"`` tests with the unsupervised per-session adaptation (:func:`train_options`).
    ``keep_trailing``: keep each file's last segment, the volunteer stopping the recording (left out by
    default, :mod:`waveman.io.mhomeges`). ``aligned_channels``: the aligned methods' spectrogram
    channels (:func:`mhomeges_spec`). ``self_train``: options of the self-training
    (:data:`SELF_TRAIN_OPTIONS`, :func:`train_options`; None values are the defaults). ``propagate``: the
    neighbours of the smoothing of every session's answers (:func:`train_options`; 0 = off).
    ``augment_keep``: the point-dropout range of the augmented training (:func:`train_options`).
    ``far_views`` (dB): the augmented training also shows its instances as seen farther away
    (:func:`train_options`, :mod:`waveman.features.attenuate`); ``yaw_views`` (degrees): turned by plus
    and minus each angle (:func:`waveman.features.align.turn`).
    ``unlabelled_distances``: the test folder's recordings at these distances join the pooled adaptation,
    unlabelled and unscored (module docstring; needs ``adapt="self-pooled"`` or ``"co-pooled"``).
    ``brightness_split``: (brighter, dimmer), two gestures whose saved answers are re-weighted within
    each test session by the instances' brightness (:mod:`waveman.evaluate.brightness`), every method's
    and every fusion's, when scoring; the jobs are not retrained. ``members``:
    models per method and seed, answering as an ensemble (module docstring). ``workers``:
    jobs trained at once, in a process pool (:func:`fit_job`; each with ``num_threads`` threads);
    a co-trained job starts once its teacher is saved. The results do not depend on it."""
    from ..io import mhomeges as mh
    from ..io.dataset import open_dataset
    from ..train.data import extract_features
    from .brightness import brightness, brightness_order, split_answers
    from .protocol import run_local
    from .run import TRAIN_PRESET, write_docs

    if preset not in TRAIN_PRESET:
        raise ValueError(f"preset {preset!r} is not one of {list(TRAIN_PRESET)}")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: must be an integer >= 1, got {workers!r}")
    if not isinstance(members, int) or isinstance(members, bool) or members < 1:
        raise ValueError(f"members: must be an integer >= 1, got {members!r}")
    self_train = {k: v for k, v in (self_train or {}).items() if v is not None}
    augment_keep = None if augment_keep is None else [float(v) for v in augment_keep]
    far_views, yaw_views = sorted(float(v) for v in far_views), sorted(float(v) for v in yaw_views)
    options = {m: train_options(m, training, adapt, self_train, propagate, augment_keep, far_views, yaw_views)
               for m in methods}  # bad options fail here
    if self_train or propagate or augment_keep or far_views or yaw_views:
        for m in methods:
            train_config(variant(m)[0], preset, epochs, 0, options[m])  # a bad value: ConfigError
    unlabelled_distances = sorted(float(v) for v in unlabelled_distances)
    if unlabelled_distances:
        if adapt not in ("self-pooled", "co-pooled"):
            raise ValueError("unlabelled distances are read by the pooled adaptation only: they go with --adapt "
                             f"self-pooled or co-pooled, not {adapt!r}")
        if leave_one_distance_out:
            raise ValueError("unlabelled distances do not go with --leave-one-distance-out")
        both = ({round(v, 3) for v in unlabelled_distances}
                & {round(float(v), 3) for v in [*train_distances, *test_distances]})
        if both:
            raise ValueError(f"unlabelled distances {sorted(both)} are training or test distances too")
    split = None if brightness_split is None else [str(g) for g in brightness_split]
    if split is not None and (len(split) != 2 or split[0] == split[1]):
        raise ValueError(f"brightness split: two different gestures (brighter,dimmer), got {split}")
    aligned_channels = tuple(aligned_channels)
    mhomeges_spec("ours", aligned_channels)  # a bad channel list fails here (ConfigError)
    if adapt == "co-pooled":
        if "baseline" not in methods or not fusion_pairs(methods):
            raise ValueError("adapt='co-pooled' co-trains the aligned methods with the raw pipeline: --methods needs "
                             f"'baseline' and an aligned method, got {list(methods)}")
        methods = ["baseline"] + [m for m in methods if m != "baseline"]  # the teacher's answers come first
    train_root, test_root = Path(train_data), Path(test_data)
    out = Path(out)
    if leave_one_distance_out and train_root.resolve() != test_root.resolve():
        raise ValueError("--leave-one-distance-out needs --train-data and --test-data to be the same folder")
    # Check the folders and what they hold before any featurising or training.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tr_recs = [r for r in mh.scan(train_root) if round(r.distance_m, 3) in np.round(train_distances, 3)]
        te_all = mh.scan(test_root)
        te_recs = [r for r in te_all if round(r.distance_m, 3) in np.round(test_distances, 3)]
        pool_recs = [r for r in te_all if round(r.distance_m, 3) in np.round(unlabelled_distances, 3)]
    skipped = list(dict.fromkeys(str(w.message) for w in caught))  # one line per folder
    for w in skipped:
        print(f"warning: {w}")
    if not tr_recs:
        raise ValueError(f"{train_root}: no recordings at the training distances {list(train_distances)}")
    if not te_recs:
        raise ValueError(f"{test_root}: no recordings at the test distances {list(test_distances)}")
    missing = sorted({round(v, 3) for v in unlabelled_distances} - {round(r.distance_m, 3) for r in pool_recs})
    if missing:
        raise ValueError(f"{test_root}: no recordings at the unlabelled distances {missing}")
    known = {r.gesture for r in tr_recs}
    if split is not None and not set(split) <= known:
        raise ValueError(f"brightness split: {sorted(set(split) - known)} not among the trained gestures {sorted(known)}")
    unknown = sorted({r.gesture for r in te_recs + pool_recs} - known)
    if unknown:
        raise ValueError(f"{test_root}: gesture(s) {unknown} are not in the training recordings {sorted(known)}; "
                         "the model cannot know them")
    users = {r.user for r in tr_recs}
    bad_hold = [u for u in holdout_users if str(u).lstrip("Uu") not in users | {r.user for r in te_recs}]
    if bad_hold:
        raise ValueError(f"--holdout-users: {bad_hold} appear in neither folder")

    if leave_one_distance_out:
        all_d = sorted({round(r.distance_m, 3) for r in mh.scan(train_root)})
        folds = [([x for x in all_d if x != d], [d]) for d in test_distances]
        need_train = all_d
    else:
        folds = [(list(train_distances), list(test_distances))]
        need_train = list(train_distances)
    path = build_dataset(train_root, test_root, need_train, list(test_distances) + unlabelled_distances, out,
                         progress=progress, keep_trailing=keep_trailing)
    ds = open_dataset(path)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"methods": {}, "folds": [], "seeds": list(seeds), "preset": preset,
                               "train_data": str(train_data), "test_data": str(test_data),
                               "train_distances": list(train_distances), "test_distances": list(test_distances),
                               "holdout_users": [f"U{str(u).lstrip('Uu')}" for u in holdout_users],
                               "leave_one_distance_out": bool(leave_one_distance_out),
                               "dataset": {"path": str(path), "sha256": ds.sha256(), "samples": len(ds)},
                               "skipped_files": skipped, "command": command, "training": training, "adapt": adapt,
                               "train_options": options, "keep_trailing": bool(keep_trailing),
                               "aligned_channels": list(aligned_channels), "self_train": self_train,
                               "propagate": int(propagate), "members": members, "augment_keep": augment_keep,
                               "unlabelled_distances": unlabelled_distances, "far_views_db": far_views,
                               "yaw_views_deg": yaw_views, "brightness_split": None}
    from .report import machine

    results["machine"] = machine()
    # (job folders of the members, training rows, distances) per method, seed and fold: read by the co-training,
    # the scoring and the fusion
    saved: dict[tuple[str, int], list[tuple[Path, np.ndarray, list, list]]] = {}
    todo: list[dict[str, Any]] = []
    specs = {}
    for method in methods:
        base, switches = variant(method)
        specs[method] = spec = mhomeges_spec(base, aligned_channels)
        view_specs = ([spec] + [replace(spec, snr_loss_db=v) for v in options[method].get("far_views_db", [])]
                      + [replace(spec, yaw_deg=v) for v in options[method].get("yaw_views_deg", [])])
        for view_spec in view_specs:  # the jobs read this cache
            extract_features(ds, view_spec, cache_dir=out / "features", progress=progress)
        for seed in seeds:
            for fold, (f_train, f_test) in enumerate(folds):
                tr, _ = splits(ds.meta, f_train, f_test, holdout_users, unlabelled_distances)
                fold_name = "lodo-" + _key(f_test[0]) if leave_one_distance_out else "fixed"
                jds = [out / "jobs" / f"{method}__s{seed}{_member_tag(k)}__{fold_name}" for k in range(members)]
                saved.setdefault((method, seed), []).append((jds, tr, f_train, f_test))
                common = {"spec": spec.key(), "preset": preset, "epochs": epochs,
                          "enhancer_iterations": enhancer_iterations, "dataset": results["dataset"]["sha256"],
                          "holdout_users": results["holdout_users"],
                          **({"unlabelled_distances": unlabelled_distances} if unlabelled_distances else {})}
                opts = options[method]
                if opts:  # plain jobs keep their old settings (and stay valid)
                    common["train"] = opts
                if switches:
                    common["variant"] = switches
                co = opts.get("adapt") == "co-pooled"
                for k, jd in enumerate(jds):
                    want = {**common, "teacher": f"baseline__s{seed}{_member_tag(k)}"} if co else common
                    rfile = jd / "result.json"
                    if rfile.exists() and json.loads(rfile.read_text()).get("settings") == want:
                        continue  # finished with these settings; otherwise made with other ones: redo
                    teacher = str(saved[("baseline", seed)][fold][0][k]) if co else None
                    todo.append({"method": method, "seed": member_seed(seed, k), "dir": str(jd),
                                 "train_distances": f_train, "test_distances": f_test, "settings": want,
                                 "options": opts, "teacher": teacher})
    ctx = {"dataset": str(path), "features": str(out / "features"), "aligned_channels": aligned_channels,
           "holdout_users": list(holdout_users),
           "unlabelled_distances": unlabelled_distances, "preset": preset, "epochs": epochs,
           "enhancer_iterations": enhancer_iterations, "labels": sorted(known), "num_threads": num_threads}
    finished = []

    def done(jd: str) -> None:
        finished.append(jd)
        if progress:
            print(f"job {len(finished)}/{len(todo)} saved: {jd}", flush=True)

    if todo:  # a co-trained job reads its teacher's saved answers: it starts once that job is finished
        at = {j["dir"]: i for i, j in enumerate(todo)}  # the teachers come first (methods: baseline first)
        needs = [[at[j["teacher"]]] if j["teacher"] in at else [] for j in todo]
        n = min(workers, len(todo))
        run_local(todo, {**ctx, "progress": progress and n == 1}, n, done, fn=fit_job, needs=needs)
    bright = sess = None
    if split is not None:  # the training sessions' brightness order, then the split of every answer
        bright, sess = brightness(ds, out / "features", results["dataset"]["sha256"]), sessions(ds.meta)
        results["brightness_split"] = brightness_order(ds.meta["gesture"], sess, bright,
                                                       saved[(methods[0], seeds[0])][0][1], split)

    def refine(a: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return a if split is None else split_answers(a, bright, sess, split)

    for method in methods:
        runs = []
        for seed in seeds:
            fold_scores = []
            for jds, tr, f_train, f_test in saved[(method, seed)]:
                jobs = [json.loads((jd / "result.json").read_text()) for jd in jds]
                sc = {**jobs[0], "seconds": sum(j["seconds"] for j in jobs)}
                a = refine(answers(jds))  # rescored: a report follows the current scoring
                sc.update(score(ds.meta, a, a["train_idx"], f_train, f_test))
                fold_scores.append(sc)
            runs.append(_merge_folds(fold_scores) if leave_one_distance_out else fold_scores[0])
        base, switches = variant(method)
        results["methods"][method] = _aggregate(runs)
        results["methods"][method]["spec"] = specs[method].to_dict()
        results["methods"][method]["variant"] = {"method": base, **switches}
    results["fusion"] = {}
    for a, b in fusion_pairs(methods):
        runs = []
        for seed in seeds:
            fold_scores = [score(ds.meta, refine(fuse([ja, jb])), tr, f_train, f_test)
                           for (ja, tr, f_train, f_test), (jb, *_) in zip(saved[(a, seed)], saved[(b, seed)])]
            runs.append(_merge_folds(fold_scores) if leave_one_distance_out else fold_scores[0])
        results["fusion"][f"{a}+{b}"] = _aggregate(runs)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "report.md").write_text("# Cross-distance evaluation (mHomeGes)\n\n" + markdown(results))
    if docs:
        section = docs_section(methods, holdout_users, leave_one_distance_out, adapt, training, train_distances,
                               test_distances, keep_trailing, aligned_channels, self_train, propagate, members,
                               augment_keep, unlabelled_distances, split, far_views, yaw_views)
        write_docs(docs, section, results, [], out)
    return results


def fit_job(job: dict[str, Any], ctx: dict[str, Any]) -> str:
    """Train and test one job of :func:`cross_distance` (one method, seed and fold) and save it in its
    folder: ``predictions.npz``, then ``result.json`` (its scores and settings; written last, so a job
    without it is not finished). A top-level function of plain arguments, so a process pool runs it;
    the features come from the run's cache. A co-trained job reads its teacher's saved answers."""
    from ..io.dataset import open_dataset
    from ..train.classifier import fit
    from ..train.data import extract_features
    from .run import TRAIN_PRESET, enhancer_config, resolve_epochs

    method, seed, preset, epochs = job["method"], job["seed"], ctx["preset"], ctx["epochs"]
    f_train, f_test = job["train_distances"], job["test_distances"]
    base, switches = variant(method)
    ds = open_dataset(ctx["dataset"])
    fs = extract_features(ds, mhomeges_spec(base, ctx["aligned_channels"]), cache_dir=ctx["features"], progress=False)
    tr, te = splits(ds.meta, f_train, f_test, ctx["holdout_users"], ctx.get("unlabelled_distances", ()))
    teacher = None
    if job["teacher"] is not None:  # the baseline's answers of this seed and fold
        with np.load(Path(job["teacher"]) / "predictions.npz") as z:
            if not np.array_equal(z["index"], te) or list(z["classes"]) != ctx["labels"]:
                raise ValueError("co-pooled: the baseline's saved predictions are not of this split")
            teacher = z["prob"]
    jd, opts = Path(job["dir"]), job["options"]
    jd.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = fit(fs, tr, method=base, test_idx=te, seed=seed, preset=TRAIN_PRESET[preset], epochs=resolve_epochs(preset, epochs),
              progress=ctx["progress"], num_threads=ctx["num_threads"], device="cpu", labels=ctx["labels"],
              enhancer_config=enhancer_config(preset, ctx["enhancer_iterations"]),
              train_config=train_config(base, preset, epochs, seed, {**opts, **switches}) if opts else None,
              sessions=sessions(ds.meta), teacher=teacher, cache_dir=ctx["features"], **({} if opts else switches))
    p = res.predictions
    np.savez(jd / "predictions.npz", index=p["index"], true=np.asarray(p["true"]).astype(str),
             pred=np.asarray(p["pred"]).astype(str), prob=p["prob"], usable=p["usable"],
             train_idx=tr, classes=np.asarray(res.classes, dtype=str))
    with np.load(jd / "predictions.npz") as z:
        sc = score(ds.meta, {k: z[k] for k in ("index", "true", "pred")}, z["train_idx"], f_train, f_test)
    sc["seconds"] = time.perf_counter() - t0
    sc["usable_fraction"] = float(np.mean(fs.usable[te]))
    sc["train_distances"], sc["test_distances"] = f_train, f_test
    sc["settings"] = job["settings"]
    tmp = jd / ".result.json.tmp"
    tmp.write_text(json.dumps(sc, indent=1))
    tmp.replace(jd / "result.json")
    return str(jd)


def fusion_pairs(methods: Sequence[str]) -> list[tuple[str, str]]:
    """(aligned method, ``baseline``) pairs a run fuses: every method of the run whose features are
    aligned, with the raw pipeline when the run has it."""
    if "baseline" not in methods:
        return []
    return [(m, "baseline") for m in methods if is_aligned(m)]


def member_seed(seed: int, k: int) -> int:
    """The training seed of member ``k`` of an ensemble of ``seed`` (member 0: ``seed`` itself)."""
    return int(seed) + MEMBER_SEED_STRIDE * int(k)


def _member_tag(k: int) -> str:
    return "" if k == 0 else f"-m{k}"


def _same_rows(zs: list[dict[str, np.ndarray]], what: str, dirs) -> None:
    ref = zs[0]
    for z in zs[1:]:
        if not (np.array_equal(z["index"], ref["index"]) and np.array_equal(z["classes"], ref["classes"])):
            raise ValueError(f"{what}: {dirs} were not tested on the same rows and classes")


def answers(job_dirs: str | Path | Sequence[str | Path]) -> dict[str, np.ndarray]:
    """The saved answers of one model (its job folder) or of an ensemble (the folders of its members,
    tested on the same rows): the arrays of ``predictions.npz`` (``index``, ``true``, ``pred``, ``prob``,
    ``usable``, ``classes``, ``train_idx``). An ensemble's ``prob`` is the mean of its members'
    probabilities and its answer the most probable class; rows unusable for the first member keep
    its answer ("none")."""
    dirs = [job_dirs] if isinstance(job_dirs, (str, Path)) else list(job_dirs)
    zs = []
    for jd in dirs:
        with np.load(Path(jd) / "predictions.npz") as z:
            zs.append({k: z[k] for k in z.files})
    _same_rows(zs, "answers", dirs)
    ref = zs[0]
    if len(zs) == 1:
        return ref
    prob = np.mean([z["prob"] for z in zs], axis=0)
    pred = np.where(ref["usable"], ref["classes"][np.argmax(prob, axis=1)], ref["pred"])
    return {**ref, "prob": prob, "pred": pred}


def fuse(models: Sequence[str | Path | Sequence[str | Path]]) -> dict[str, np.ndarray]:
    """Late fusion of the saved predictions of models tested on the same rows (each a job folder, or
    the member folders of an ensemble, :func:`answers`): the answer is the class with the largest
    product of the models' probabilities (sum of log-probabilities). A row unusable for one model
    (zero probabilities) is left to the others; a row unusable for all keeps the first model's answer."""
    zs = [answers(m) for m in models]
    _same_rows(zs, "fuse", list(models))
    ref = zs[0]
    logp = sum(np.log(np.clip(z["prob"], 1e-6, None)) * z["usable"][:, None] for z in zs)
    any_usable = np.any([z["usable"] for z in zs], axis=0)
    pred = np.where(any_usable, ref["classes"][np.argmax(logp, axis=1)], ref["pred"])
    prob = np.exp(logp - logp.max(1, keepdims=True))
    return {"index": ref["index"], "true": ref["true"], "pred": pred, "prob": prob / prob.sum(1, keepdims=True),
            "usable": any_usable, "classes": ref["classes"]}


def docs_section(methods: Sequence[str], holdout_users: Sequence[str], leave_one_distance_out: bool,
                 adapt: str, training: str = "plain", train_distances: Sequence[float] = TRAIN_DISTANCES,
                 test_distances: Sequence[float] = TEST_DISTANCES, keep_trailing: bool = False,
                 aligned_channels: Sequence[str] = ALIGNED_CHANNELS, self_train: dict[str, Any] | None = None,
                 propagate: int = 0, members: int = 1, augment_keep: Sequence[float] | None = None,
                 unlabelled_distances: Sequence[float] = (), brightness_split: Sequence[str] | None = None,
                 far_views: Sequence[float] = (), yaw_views: Sequence[float] = ()) -> str:
    """The docs/results.md section a run writes: one per split (held-out participants other than
    :data:`HOLDOUT_USERS` are named, ``cross_distance_holdout-806-810``), adaptation, training, distances other
    than the default ones (``_train<lo>-<hi>m``, ``_test<lo>-<hi>m`` or ``_test<d>m``), for runs of
    the ablation rows ``_ablation``, for runs that keep the files' last segments ``_keep-trailing``
    for aligned channels other than :data:`ALIGNED_CHANNELS` (``_channels-DT-XT-ZT``) and for
    self-training options other than the defaults (``_self-train-k0.8-e8``), for smoothed answers
    (``_propagate-k5``), for ensembles (``_members-3``) and for a point-dropout range of the augmented
    training other than :data:`MHOMEGES_TRAIN`'s (``_dropout-0.1-1``) and for unlabelled distances in the
    adaptation (``_unlabelled1.8-2.4m``) and for a brightness split (``_split-lift-up``) and for farther
    or turned views in training (``_far-3-6-9db``, ``_yaw-15-30deg``), so runs never overwrite each other's
    tables."""
    from .protocol import ABLATION_ROWS

    users = sorted(str(u).lstrip("Uu") for u in holdout_users)
    name = "cross_distance_lodo" if leave_one_distance_out else (
        "cross_distance_holdout" + ("" if users == sorted(HOLDOUT_USERS) else "-" + "-".join(users))
        if holdout_users else "cross_distance")
    for tag, dists, default in (("train", train_distances, TRAIN_DISTANCES), ("test", test_distances, TEST_DISTANCES)):
        d = sorted(np.round(np.asarray(dists, float), 3))
        if d != sorted(default) and not leave_one_distance_out:  # LODO: one section, whatever the distances
            name += f"_{tag}{_key(d[0])}" + (f"-{_key(d[-1])}m" if len(d) > 1 else "m")
    ablation = {v for _, v in ABLATION_ROWS} - {"ours", "baseline"}
    return (name + ("" if adapt == "none" else f"_{adapt}") + ("" if training == "plain" else f"_{training}")
            + ("_ablation" if ablation & set(methods) else "") + ("_keep-trailing" if keep_trailing else "")
            + ("" if tuple(aligned_channels) == ALIGNED_CHANNELS else "_channels-" + "-".join(aligned_channels))
            + _self_train_tag(self_train) + (f"_propagate-k{propagate}" if propagate else "")
            + (f"_members-{members}" if members > 1 else "")
            + ("" if augment_keep is None else "_dropout-" + "-".join(f"{v:g}" for v in augment_keep))
            + (f"_unlabelled{_key(min(unlabelled_distances))}" + (f"-{_key(max(unlabelled_distances))}m"
               if len(unlabelled_distances) > 1 else "m") if len(unlabelled_distances) else "")
            + ("" if brightness_split is None else "_split-" + "-".join(brightness_split))
            + ("_far-" + "-".join(f"{v:g}" for v in far_views) + "db" if len(far_views) else "")
            + ("_yaw-" + "-".join(f"{v:g}" for v in yaw_views) + "deg" if len(yaw_views) else ""))


def _self_train_tag(self_train: dict[str, Any] | None) -> str:
    from ..train.adapt import SELF_TRAIN_EPOCHS, SELF_TRAIN_KEEP

    st = self_train or {}
    keep, ep = st.get("self_train_keep", SELF_TRAIN_KEEP), st.get("self_train_epochs", SELF_TRAIN_EPOCHS)
    return "" if (keep, ep) == (SELF_TRAIN_KEEP, SELF_TRAIN_EPOCHS) else f"_self-train-k{keep:g}-e{ep}"


def _merge_folds(folds: list[dict[str, Any]]) -> dict[str, Any]:
    """One LODO run: each fold scores its own left-out distance; means are over distances."""
    out: dict[str, Any] = {"per_distance": {}, "num": 0}
    groups = ("seen_participants", "held_out_participants", "near_heldout", "near_held_out_participants")
    for g in groups:
        out[g] = {"per_distance": {}, "num": 0, "participants": []}
    for f in folds:
        out["per_distance"].update(f["per_distance"])
        out["num"] += f["num"]
        for g in groups[:2]:
            out[g]["per_distance"].update(f[g]["per_distance"])
            out[g]["num"] += f[g]["num"]
            out[g]["participants"] = sorted(set(out[g]["participants"]) | set(f[g]["participants"]))
    for blk in [out] + [out[g] for g in groups]:
        v = [x for x in blk["per_distance"].values() if x is not None]
        blk["test_mean"] = float(np.mean(v)) if v else None
    return out


def _pct(v, s=None) -> str:
    if v is None:
        return "--"
    return f"{100 * v:.1f}" + (f" ± {100 * s:.1f}" if s else "")


def markdown(res: dict[str, Any]) -> str:
    """The report: one row per method and participant group, one column per test distance."""
    from ..train.adapt import PROPAGATE_ALPHA, SELF_TRAIN_KEEP, SNR_REFERENCE_QUANTILE

    L = []
    if res.get("command"):
        L += ["Command:", "", "```", res["command"], "```", ""]
    ds = res["dataset"]
    L += [f"Data: train `{res['train_data']}` at {res['train_distances']} m, test `{res['test_data']}` at "
          f"{res['test_distances']} m" + (" (leave-one-distance-out: each test distance is left out of training "
                                          "in turn, training on all the others)" if res["leave_one_distance_out"] else "")
          + f"; held-out participants: {res['holdout_users'] or 'none'}; {ds['samples']} instances, each file's "
          + "last segment (the volunteer stopping the recording) " + ("kept " if res.get("keep_trailing") else "left out ")
          + f"(dataset sha256 `{ds['sha256'][:16]}…`); preset `{res['preset']}`, seeds {res['seeds']}.",
          f"Machine: {res['machine']}.", ""]
    L += [f"Splits: training = the train folder's instances at the training distances by participants not held "
          f"out, except every {HELD_OUT_FOLD}th repetition (kept as the same-distance reference); test = the "
          "test folder's instances at the test distances, grouped by whether the participant was trained on. "
          "Features: the project's alignment and spectrograms (`waveman.train.data`) with the IWR1443 windows of "
          f"`waveman.evaluate.crossdistance.mhomeges_spec`, aligned channels "
          f"{', '.join(res['aligned_channels'])}"
          + (f" (ST, the SNR against time, referenced to its session: `waveman.train.adapt.reference_snr`, the "
             f"session's {SNR_REFERENCE_QUANTILE:.0%} SNR quantile at the window centre)" if "ST" in res["aligned_channels"] else "")
          + "; training: `waveman.train.classifier.fit`; every number "
          "is scored from the saved predictions (`jobs/*/predictions.npz`).", ""]
    opts = {m: o for m, o in res.get("train_options", {}).items() if o}
    if opts:
        L += [f"Training options on top of the preset (`training=\"{res.get('training', 'plain')}\"`, "
              f"`adapt=\"{res.get('adapt', 'none')}\"`; `waveman.evaluate.crossdistance.train_options`): "
              + "; ".join(f"{m}: `{json.dumps(o, sort_keys=True)}`" for m, o in opts.items())
              + ("" if set(opts) >= set(res["methods"]) else "; the other methods train with the preset alone") + ".", ""]

    st = res.get("self_train") or {}
    share = ("more confident half" if st.get("self_train_keep", SELF_TRAIN_KEEP) == SELF_TRAIN_KEEP
             else f"most confident {st['self_train_keep']:.0%}")
    tuned = "" if "self_train_epochs" not in st else f" for {st['self_train_epochs']} epochs"
    if res.get("adapt", "none") != "none":
        L += ["Session adaptation (`waveman.train.adapt`, unsupervised, no label of a test session is used): every "
              "input has the mean input of its session (one participant at one distance) subtracted, and each "
              "session is classified with BatchNorm statistics re-estimated on its own inputs (AdaBN)."
              + (" Self-training (`adapt=\"self\"`): each session is then answered by a copy of the model "
                 f"fine-tuned{tuned} on the session's class-balanced, {share} of its own answers (pseudo-labels) "
                 "together with labelled training rows, and adapted with AdaBN again."
                 if res["adapt"] == "self" else "")
              + (f" Pooled self-training (`adapt=\"self-pooled\"`): the balanced, {share} of every test "
                 f"session's answers is pooled, one copy of the model is fine-tuned{tuned} on the pool together with "
                 "labelled training rows, in two rounds (each labels with the previous copy), and each session is "
                 "answered by that copy after AdaBN on the session."
                 if res["adapt"] in ("self-pooled", "co-pooled") else "")
              + (" Co-training (`adapt=\"co-pooled\"`): for the aligned methods, the pseudo-labels come from the "
                 "product of the model's probabilities and the baseline's saved answers of the same seed (the raw "
                 "view as the teacher); the fine-tuned copy still answers alone. The baseline self-trains on its "
                 "own answers." if res["adapt"] == "co-pooled" else "")
              + (f" Neighbourhood smoothing (`propagate_k={res['propagate']}`, `waveman.train.adapt.propagate`): "
                 "every method's answers, the baseline's included, are then smoothed within each session: the "
                 f"log-probabilities of a row are mixed with the mean of those of its {res['propagate']} nearest rows "
                 f"(cosine similarity of the centred inputs) with weight {PROPAGATE_ALPHA:g}."
                 if res.get("propagate") else "")
              + (f" Unlabelled distances ({', '.join(f'{v:g}' for v in res['unlabelled_distances'])} m): the test "
                 "folder's recordings there join the test sessions of the pooled adaptation, unlabelled; they are "
                 "scored on their own below, in none of the groups."
                 if res.get("unlabelled_distances") else ""), ""]
    if res.get("far_views_db"):
        L += [f"Farther views (`far_views_db={res['far_views_db']}`, `waveman.features.attenuate`): the augmented "
              "methods train on every instance, at random and with equal odds, as recorded or as the radar would "
              "see it with every reflection " + ", ".join(f"{v:g}" for v in res["far_views_db"])
              + " dB weaker (40 log10(R'/R) of the radar equation): the points under the instance's lowest SNR "
              "are dropped, and the empty frames at its ends cut.", ""]
    if res.get("yaw_views_deg"):
        L += [f"Turned views (`yaw_views_deg`, `waveman.features.align.turn`): the augmented methods train on "
              "every instance, at random and with equal odds among all views, as recorded or turned about its "
              "vertical axis by " + ", ".join(f"+-{v:g}" for v in res["yaw_views_deg"]) + " degrees, as if made "
              "facing off the radar's axis (positions turned; the radial velocities as measured).", ""]
    bs = res.get("brightness_split")
    if bs:
        L += [f"Brightness split (`brightness_split={bs['pair']}`, `waveman.evaluate.brightness`): in "
              f"each test session, the rows answered {bs['pair'][0]} or {bs['pair'][1]} are told apart by their "
              "brightness (the mean SNR of the instance's points): a two-Gaussian mixture is fitted to it, and its "
              f"likelihood ratio multiplies the odds of {bs['pair'][0]} against {bs['pair'][1]} "
              "(`waveman.train.adapt.split_pair`); every method's and fusion's saved answers, when scoring. In "
              f"training, {bs['pair'][0]} is the brighter in {bs['brighter_in']} of {bs['training_sessions']} sessions"
              + (f" (Cohen's d {bs['d_min']:.1f} at least, median {bs['d_median']:.1f})." if bs["training_sessions"] else "."),
              ""]
    if res.get("members", 1) > 1:
        L += [f"Ensembles (`members={res['members']}`, `waveman.evaluate.crossdistance.answers`): each method's answer "
              f"for seed s is the mean of the probabilities of {res['members']} models trained alike with the seeds "
              f"s, s + {MEMBER_SEED_STRIDE}, ...; a co-trained member learns from the baseline's member of the same "
              "seed.", ""]
    if res.get("skipped_files"):
        L += [f"Reader: {w}" for w in res["skipped_files"]] + [""]
    fused = {f"{k} (late fusion)": v for k, v in res.get("fusion", {}).items()}
    rows = {**res["methods"], **fused}
    if fused:
        L += ["Late fusion (`waveman.evaluate.crossdistance.fuse`): for each seed, the saved class probabilities of an "
              "aligned method and of the baseline (raw) are multiplied and the most probable class is the answer. Two "
              "separately trained views, not one model: the runtime serves one model.", ""]
    dists = sorted({k for m in rows.values() for k in m["per_distance"]}, key=float)
    L += ["Accuracy (%), mean ± std over seeds:", "",
          "| method | participants | " + " | ".join(f"{d} m" for d in dists) + " | test-mean | n |",
          "|---|---|" + "---|" * (len(dists) + 2)]
    for name, m in rows.items():
        for g, label in (("", "all"), ("seen_participants", "seen in training"),
                         ("held_out_participants", "never trained on")):
            blk = m if not g else m[g]
            if not blk.get("num"):
                continue
            who = label + (f" ({', '.join(blk['participants'])})" if g and blk.get("participants") else "")
            L.append(f"| {name} | {who} | " + " | ".join(
                _pct(blk["per_distance"].get(d), blk.get("per_distance_std", {}).get(d)) for d in dists)
                + f" | {_pct(blk['test_mean'], blk.get('test_std'))} | {blk['num']} |")
    L.append("")
    parts = sorted({p for m in rows.values() for p in m.get("per_participant", {})})
    if parts:
        L += ["Per participant at the test distances (%, mean over seeds):", "",
              "| method | " + " | ".join(parts) + " |", "|---|" + "---|" * len(parts)]
        L += [f"| {n} | " + " | ".join(_pct(m.get("per_participant", {}).get(p)) for p in parts) + " |"
              for n, m in rows.items()]
        L.append("")
    conf = [(n, m["confusions"]) for n, m in rows.items() if m.get("confusions")]
    if conf:
        L += ["Most frequent confusions at the test distances, participants never trained on (true > answer: "
              "instances, mean over seeds):", ""]
        L += [f"- {n}: " + ", ".join(f"{k.replace('>', ' > ')} {v:.0f}" for k, v in c.items()) for n, c in conf]
        L.append("")
    aligned = [(n, m["held_out_participants"]) for n, m in res["methods"].items()
               if is_aligned(n) and m["held_out_participants"].get("num")]
    if aligned:
        L += ["Target (issue 6): the aligned pipeline >= 90 % at the test distances for participants it never "
              "trained on; measured " + ", ".join(f"{n} {_pct(h['test_mean'], h.get('test_std'))} %" for n, h in aligned)
              + ".", ""]
    near = [(n, m["near_heldout"], m["near_held_out_participants"]) for n, m in res["methods"].items()]
    if any(a.get("num") for _, a, _ in near):
        L += ["Same-distance reference (held-out repetitions at the training distances):", ""]
        for n, a, b in near:
            L.append(f"- {n}: seen participants {_pct(a['test_mean'], a.get('test_std'))} % (n={a['num']})"
                     + (f", held-out participants {_pct(b['test_mean'], b.get('test_std'))} % (n={b['num']})"
                        if b.get("num") else ""))
        L.append("")
    pool = [(n, m["unlabelled"]) for n, m in res["methods"].items() if m.get("unlabelled", {}).get("num")]
    if pool:
        L += ["The unlabelled rows, answered like the test rows (all participants, %):", ""]
        L += [f"- {n}: {_pct(b['test_mean'], b.get('test_std'))} % (n={b['num']}; "
              + ", ".join(f"{d} m {_pct(v)}" for d, v in b["per_distance"].items()) + ")" for n, b in pool]
        L.append("")
    return "\n".join(L)
