"""Measurements of the representation on a labelled dataset (what `waveman features` prints).

- cross-position spectrogram correlation (per gesture, each position against P1), raw vs aligned;
- the consistency metrics of :mod:`waveman.features.metrics`, raw vs aligned;
- user-position error of :func:`~waveman.features.align.align` against the dataset's truth;
- nearest-centroid cross-position accuracy of every channel triple (train at P1, test elsewhere),
  the measurement behind the default recognition channels.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.manifold import TSNE

from ..progress import bar as progress_bar
from .align import USER_ESTIMATORS, AlignConfig, align
from .metrics import consistency_metrics
from .spectrogram import CHANNELS, FeatureConfig, spectrograms
from .table import frame_of

#: The seven channels of the paper (Section III-C); ST, the points' SNR, is left out of this report.
ALL_CHANNELS = tuple(c for c in CHANNELS if c != "ST")


@dataclass
class Computed:
    """Spectrograms of every channel for a selection of samples, raw and aligned."""

    index: np.ndarray                 # dataset rows
    gesture: np.ndarray
    position: np.ndarray
    participant: np.ndarray
    raw: np.ndarray                   # (N, 7, H, T), raw preset, ALL_CHANNELS order
    aligned: np.ndarray               # (N, 7, H, T), aligned preset
    usable: np.ndarray                # (N,) bool
    user: np.ndarray                  # (N, 3) estimated range_m, azimuth_deg, elevation_deg (NaN if unusable)
    truth: np.ndarray                 # (N, 3) the dataset's distance_m, azimuth_deg, elevation_deg (NaN if absent)
    centre: np.ndarray | None = None  # (N, 3) the eq. (rt_centroid) estimate (Aligned.centre)
    truth_motion: np.ndarray | None = None  # (N, 3) motion_distance_m/azimuth_deg/elevation_deg (simulator)
    travel: np.ndarray | None = None  # (N, 2) lateral travel [m] over the gesture, raw and aligned
    aligned_raw_windows: np.ndarray | None = None  # (N, 7, H, T) aligned points, raw preset's windows
    seconds_per_instance: float = float("nan")
    reasons: dict[str, int] = field(default_factory=dict)
    #: (N, 3) estimates of the other point estimators (``AlignConfig.user_estimator`` values
    #: besides the configured one and ``rt_centroid``, which is ``centre``)
    other_users: dict[str, np.ndarray] = field(default_factory=dict)

    def channels(self, which: str, names: Sequence[str]) -> np.ndarray:
        arr = {"raw": self.raw, "aligned": self.aligned, "aligned_raw_windows": self.aligned_raw_windows}[which]
        return arr[:, [ALL_CHANNELS.index(c) for c in names]]


def lateral_travel(aligned) -> float:
    """Lateral (x) travel over the instance [m]: slope of a line fitted to every point's x against
    its frame number, times the frames spanned. A swipe's sign must survive alignment."""
    pts, offsets = aligned.points, aligned.offsets
    if len(pts) < 2:
        return float("nan")
    t = frame_of(offsets).astype(np.float64)
    if t.max() == t.min():
        return float("nan")
    return float(np.polyfit(t, pts[:, 0], 1)[0] * (t.max() - t.min()))


def select(meta: dict[str, np.ndarray], max_per_group: int, seed: int = 0,
           positions: Sequence[str] | None = None) -> np.ndarray:
    """Rows of gesture samples (kind == "gesture" when the column exists), at most
    ``max_per_group`` per (gesture, position), seeded."""
    n = len(meta["gesture"])
    ok = np.ones(n, bool)
    if "kind" in meta:
        ok &= meta["kind"].astype(str) == "gesture"
    pos = meta["position"].astype(str)
    if positions is not None:
        ok &= np.isin(pos, list(positions))
    else:
        ok &= pos != "free"
    rng = np.random.default_rng(seed)
    out = []
    g = meta["gesture"].astype(str)
    for key in sorted(set(zip(g[ok], pos[ok]))):
        rows = np.flatnonzero(ok & (g == key[0]) & (pos == key[1]))
        if len(rows) > max_per_group:
            rows = np.sort(rng.choice(rows, max_per_group, replace=False))
        out.append(rows)
    if not out:
        raise ValueError("no gesture samples with a position in the dataset")
    return np.concatenate(out)


def compute(dataset, rows: np.ndarray, align_config: AlignConfig = AlignConfig(), method: str = "paper",
            bins: int = 32, time_steps: int = 32, progress: bool = True, frames: Sequence | None = None,
            with_raw: bool = True, weight: str = "count", other_users: bool = True) -> Computed:
    """Raw and aligned spectrograms (all channels) and user estimates for ``rows``
    (``frames``: the instances of ``rows`` already read, to skip the file; ``other_users``: also
    the estimates of the point estimators not configured)."""
    raw_cfg = FeatureConfig.preset("raw").replace(channels=ALL_CHANNELS, bins=bins, time_steps=time_steps,
                                                  weight=weight)
    al_cfg = FeatureConfig.preset("aligned", align_config.reference_distance_m).replace(
        channels=ALL_CHANNELS, bins=bins, time_steps=time_steps, weight=weight)
    meta = dataset.meta
    n = len(rows)
    raw = np.zeros((n,) + raw_cfg.shape, np.float32)
    aligned = np.zeros_like(raw)
    # the aligned points in the raw preset's windows: correlations at equal bin widths (coarse bins
    # alone raise the correlation of sparse pictures, so raw vs aligned windows is not like for like)
    aligned_rw = np.zeros_like(raw) if with_raw else None
    usable = np.zeros(n, bool)
    user = np.full((n, 3), np.nan)
    others = {e: np.full((n, 3), np.nan) for e in USER_ESTIMATORS
              if other_users and e not in (align_config.user_estimator, "rt_centroid")}
    centre = np.full((n, 3), np.nan)
    reasons: dict[str, int] = {}
    travel = np.full((n, 2), np.nan)
    spent = 0.0
    for k, i in enumerate(progress_bar(rows, progress, desc=f"features ({method})", unit="sample")):
        inst = dataset[int(i)].frames if frames is None else frames[k]
        if with_raw:  # raw = the same cleaning (finite, moving points) without geometric alignment
            plain = align(inst, align_config, method="none")
            raw[k] = spectrograms(plain, raw_cfg)
            travel[k, 0] = lateral_travel(plain)
        t0 = time.perf_counter()
        out = align(inst, align_config, method=method)
        aligned[k] = spectrograms(out, al_cfg)
        spent += time.perf_counter() - t0
        if with_raw:
            aligned_rw[k] = spectrograms(out, raw_cfg)
        usable[k] = out.usable
        travel[k, 1] = lateral_travel(out)
        if not out.usable:
            reasons[out.reason] = reasons.get(out.reason, 0) + 1
        if out.user is not None:
            user[k] = (out.user.range_m, out.user.azimuth_deg, out.user.elevation_deg)
        if out.centre is not None:
            centre[k] = (out.centre.range_m, out.centre.azimuth_deg, out.centre.elevation_deg)
        for e, arr in others.items():
            u = align(inst, replace(align_config, user_estimator=e), method=method).user
            if u is not None:
                arr[k] = (u.range_m, u.azimuth_deg, u.elevation_deg)

    def columns(prefix: str) -> np.ndarray:
        t = np.full((n, 3), np.nan)
        for j, col in enumerate(("distance_m", "azimuth_deg", "elevation_deg")):
            if prefix + col in meta:
                t[:, j] = meta[prefix + col][rows].astype(float)
        return t

    return Computed(rows, meta["gesture"][rows].astype(str), meta["position"][rows].astype(str),
                    meta["participant"][rows].astype(str) if "participant" in meta else np.array([""] * n),
                    raw, aligned, usable, user, columns(""), centre, columns("motion_"), travel,
                    aligned_rw, spent / max(n, 1), reasons, others)


class SampleSet:
    """In-memory stand-in for :class:`~waveman.io.dataset.Dataset` (``len``, ``ds[i]``, ``meta``)
    over a list of Samples, e.g. the mHomeGes recordings of :func:`waveman.io.mhomeges.load_samples`."""

    def __init__(self, samples: Sequence, description: dict[str, Any] | None = None) -> None:
        if not samples:
            raise ValueError("no samples")
        self.samples = list(samples)
        self.description = description or {}
        keys = sorted({k for s in self.samples for k in s.meta})
        self.meta = {}
        for k in keys:
            vals = [s.meta.get(k) for s in self.samples]
            self.meta[k] = np.array(vals, dtype=object if any(isinstance(v, str) or v is None for v in vals)
                                    else None)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int):
        return self.samples[i]


def _zscore_rows(x: np.ndarray) -> np.ndarray:
    x = x.reshape(len(x), -1).astype(np.float64)
    x = x - x.mean(1, keepdims=True)
    s = np.linalg.norm(x, axis=1, keepdims=True)
    return np.divide(x, s, out=np.zeros_like(x), where=s > 0)


def position_correlation(specs: np.ndarray, gesture: np.ndarray, position: np.ndarray,
                         reference: str = "P1") -> dict[str, dict[str, float]]:
    """Per gesture and position: the mean Pearson correlation between its spectrograms and the
    same gesture's spectrograms at ``reference`` (all sample pairs)."""
    z = _zscore_rows(specs)
    out: dict[str, dict[str, float]] = {}
    for g in np.unique(gesture):
        ref = z[(gesture == g) & (position == reference)]
        if not len(ref):
            continue
        out[g] = {}
        for p in np.unique(position[gesture == g]):
            if p == reference:
                continue
            other = z[(gesture == g) & (position == p)]
            out[g][p] = float((other @ ref.T).mean())
    return out


def self_correlation(specs: np.ndarray, gesture: np.ndarray, position: np.ndarray,
                     reference: str = "P1") -> float:
    """Mean Pearson correlation between two different samples of the same gesture at
    ``reference`` (averaged over gestures): the ceiling cross-position correlation is read against."""
    z = _zscore_rows(specs)
    vals = []
    for g in np.unique(gesture):
        r = z[(gesture == g) & (position == reference)]
        if len(r) > 1:
            vals.append(float((r @ r.T)[np.triu_indices(len(r), 1)].mean()))
    return float(np.mean(vals)) if vals else float("nan")


def position_errors(c: Computed, estimate: np.ndarray | None = None,
                    truth: np.ndarray | None = None) -> dict[str, dict[str, float]]:
    """Median absolute error of an estimated user position (default ``c.user``) against a truth
    (default ``c.truth``, the hand centroid) per position (range m, angles deg), and the median
    signed range error ``range_bias_m`` (estimate - truth)."""
    est = c.user if estimate is None else estimate
    tru = c.truth if truth is None else truth
    out = {}
    for p in np.unique(c.position):
        m = (c.position == p) & np.isfinite(est[:, 0]) & np.isfinite(tru[:, 0])
        if not m.any():
            continue
        d = est[m] - tru[m]
        err = np.abs(d)
        out[p] = {"range_m": float(np.median(err[:, 0])), "azimuth_deg": float(np.median(err[:, 1])),
                  "elevation_deg": float(np.median(err[:, 2])), "range_bias_m": float(np.median(d[:, 0])),
                  "n": int(m.sum())}
    return out


def user_estimators(c: Computed) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """Errors of the user estimators (``user`` = ``Aligned.user`` under the configured estimator,
    ``centre`` = ``Aligned.centre``, the eq. (rt_centroid) estimate, and the other point estimators
    by name) against each truth the dataset holds: ``hand``
    (distance_m/azimuth_deg/elevation_deg) and, from the simulator, ``motion`` (the power
    centroid of the moving body, motion_*)."""
    truths = {"hand": c.truth}
    if c.truth_motion is not None and np.isfinite(c.truth_motion[:, 0]).any():
        truths["motion"] = c.truth_motion
    ests = {"user": c.user}
    ests.update(c.other_users)
    if c.centre is not None:
        ests["centre"] = c.centre
    return {e: {t: position_errors(c, est, tru) for t, tru in truths.items()} for e, est in ests.items()}


def nearest_centroid_accuracy(x: np.ndarray, gesture: np.ndarray, position: np.ndarray,
                              train: Sequence[str]) -> tuple[float, dict[str, float]]:
    """Train a nearest-centroid classifier (correlation distance) on ``train`` positions, test
    on the others: (mean unseen accuracy, per-position accuracy)."""
    z = _zscore_rows(x)
    tr = np.isin(position, list(train))
    labels = np.unique(gesture[tr])
    cent = _zscore_rows(np.stack([z[tr & (gesture == g)].mean(0) for g in labels]))
    pred = labels[np.argmax(z @ cent.T, axis=1)]
    per = {p: float((pred[position == p] == gesture[position == p]).mean()) for p in np.unique(position)}
    unseen = [v for p, v in per.items() if p not in train]
    return (float(np.mean(unseen)) if unseen else float("nan")), per


def channel_triples(c: Computed, which: str = "aligned", train: Sequence[str] = ("P1",)) -> list[dict[str, Any]]:
    """Every channel triple ranked by nearest-centroid unseen-position accuracy."""
    rows = []
    ok = c.usable if which == "aligned" else np.ones(len(c.usable), bool)
    for triple in itertools.combinations(ALL_CHANNELS, 3):
        acc, per = nearest_centroid_accuracy(c.channels(which, triple)[ok], c.gesture[ok], c.position[ok], train)
        rows.append({"channels": list(triple), "unseen_accuracy": acc, "per_position": per})
    rows.sort(key=lambda r: -r["unseen_accuracy"])
    return rows


def logistic_accuracy(x: np.ndarray, gesture: np.ndarray, position: np.ndarray, train: Sequence[str],
                      seed: int = 0) -> tuple[float, dict[str, float]]:
    """Same protocol with a multinomial logistic regression on the flattened spectrograms."""
    x = x.reshape(len(x), -1)
    tr = np.isin(position, list(train))
    clf = LogisticRegression(max_iter=300, C=1.0, random_state=seed).fit(x[tr], gesture[tr])
    pred = clf.predict(x)
    per = {p: float((pred[position == p] == gesture[position == p]).mean()) for p in np.unique(position)}
    unseen = [v for p, v in per.items() if p not in train]
    return (float(np.mean(unseen)) if unseen else float("nan")), per


def metrics_of(specs: np.ndarray, gesture: np.ndarray, position: np.ndarray) -> dict[str, float]:
    """IGD / CentroidSpread / CSI on flattened spectrograms (each sample z-scored, so metrics do
    not reward a mere change of contrast)."""
    return consistency_metrics(_zscore_rows(specs), gesture, position)


def manifold_embeddings(c: Computed, channels: Sequence[str], seed: int = 0) -> dict[str, np.ndarray]:
    """The 2-D t-SNE manifold of the z-scored spectrograms (the paper's Fig. 4 view): ``raw`` of
    every sample, ``aligned`` of the usable ones."""
    out = {}
    for which in ("raw", "aligned"):
        ok = np.ones(len(c.index), bool) if which == "raw" else c.usable
        x = _zscore_rows(c.channels(which, channels)[ok])
        perplexity = float(min(30, max(5, (len(x) - 1) // 4)))
        out[which] = TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(x)
    return out


def consistency(c: Computed, channels: Sequence[str],
                manifold: dict[str, np.ndarray] | None = None) -> dict[str, dict[str, dict[str, float]]]:
    """IGD / CentroidSpread / CSI raw and aligned: ``metrics`` on the spectrograms and, with the
    embeddings of :func:`manifold_embeddings`, ``metrics_manifold`` on the t-SNE manifold."""
    ok = c.usable
    out = {"metrics": {"raw": metrics_of(c.channels("raw", channels), c.gesture, c.position),
                       "aligned": metrics_of(c.channels("aligned", channels)[ok], c.gesture[ok], c.position[ok])}}
    if manifold is not None:
        out["metrics_manifold"] = {"raw": consistency_metrics(manifold["raw"], c.gesture, c.position),
                                   "aligned": consistency_metrics(manifold["aligned"], c.gesture[ok], c.position[ok])}
    return out


def summarise(c: Computed, channels: Sequence[str], train: Sequence[str] = ("P1",),
              manifold: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    """Everything `waveman features` reports, as a JSON-friendly dict (``manifold``: the
    embeddings of :func:`manifold_embeddings`, whose metrics are reported as well)."""
    ok = c.usable
    raw = c.channels("raw", channels)
    al = c.channels("aligned", channels)
    ref = train[0]
    corr_raw = position_correlation(raw, c.gesture, c.position, ref)
    corr_al = position_correlation(al[ok], c.gesture[ok], c.position[ok], ref)
    corr = {"raw": corr_raw, "aligned": corr_al}
    within = {"raw": self_correlation(raw, c.gesture, c.position, ref),
              "aligned": self_correlation(al[ok], c.gesture[ok], c.position[ok], ref)}
    if c.aligned_raw_windows is not None:
        arw = c.channels("aligned_raw_windows", channels)[ok]
        corr["aligned_raw_windows"] = position_correlation(arw, c.gesture[ok], c.position[ok], ref)
        within["aligned_raw_windows"] = self_correlation(arw, c.gesture[ok], c.position[ok], ref)
    acc_raw = nearest_centroid_accuracy(raw, c.gesture, c.position, train)
    acc_al = nearest_centroid_accuracy(al[ok], c.gesture[ok], c.position[ok], train)
    nc = {"train": list(train), "raw": {"unseen_accuracy": acc_raw[0], "per_position": acc_raw[1]},
          "aligned": {"unseen_accuracy": acc_al[0], "per_position": acc_al[1]}}
    if c.aligned_raw_windows is not None:
        a = nearest_centroid_accuracy(c.channels("aligned_raw_windows", channels)[ok], c.gesture[ok], c.position[ok],
                                      train)
        nc["aligned_raw_windows"] = {"unseen_accuracy": a[0], "per_position": a[1]}
    return {
        "channels": list(channels),
        "samples": int(len(c.index)),
        "usable_fraction": float(ok.mean()),
        "unusable_reasons": c.reasons,
        "align_ms_per_instance": 1e3 * c.seconds_per_instance,
        "reference_position": ref,
        "correlation_vs_P1": corr,
        "correlation_within_P1": within,
        **consistency(c, channels, manifold),
        "position_error": position_errors(c),
        "user_estimators": user_estimators(c),
        "lateral_travel_m": {g: {p: {"raw": float(np.nanmedian(c.travel[(c.gesture == g) & (c.position == p), 0])),
                                     "aligned": float(np.nanmedian(c.travel[(c.gesture == g) & (c.position == p) & ok, 1]))}
                                 for p in np.unique(c.position)}
                             for g in np.unique(c.gesture) if g.startswith("swipe")},
        "nearest_centroid": nc,
    }


#: One-at-a-time variations of AlignConfig around its defaults (the sweep behind the defaults).
SWEEP: tuple[tuple[str, tuple[Any, ...]], ...] = (
    ("amplitude_threshold", (0.0, 0.1, 0.2, 0.5)),
    ("min_speed_mps", (0.0, 0.1, 0.2)),
    ("dbscan_eps_m", (0.1, 0.15, 0.25, 0.4)),
    ("dbscan_min_samples", (3, 5, 10)),
    ("denoise", ("before", "after", "off")),
    ("tau_y_m", (0.3, 100.0)),
    ("user_estimator", ("front", "fastest", "rt_centroid")),
    ("user_range_quantile", (0.05, 0.1, 0.15, 0.2)),
)


def sweep(dataset, rows: np.ndarray, base: AlignConfig, method: str, channels: Sequence[str],
          train: Sequence[str] = ("P1",), progress: bool = True) -> list[dict[str, Any]]:
    """For each variation in :data:`SWEEP`: median (over positions) of the per-position median
    user-position errors, nearest-centroid unseen accuracy and the consistency metrics."""
    frames = [dataset[int(i)].frames for i in progress_bar(rows, progress, desc="reading", unit="sample")]
    out = []
    variants = [(k, v) for k, values in SWEEP for v in values]
    for key, value in progress_bar(variants, progress, desc="sweep"):
        cfg = base.replace(**{key: value})
        c = compute(dataset, rows, cfg, method, frames=frames, with_raw=False, progress=False, other_users=False)
        ok = c.usable
        pe = position_errors(c)
        pc = position_errors(c, c.centre)
        al = c.channels("aligned", channels)
        acc = nearest_centroid_accuracy(al[ok], c.gesture[ok], c.position[ok], train)[0] if ok.any() else float("nan")
        m = metrics_of(al[ok], c.gesture[ok], c.position[ok]) if ok.sum() > 2 else {}
        out.append({"key": key, "value": value, "default": getattr(base, key) == value,
                    "range_cm": 100 * float(np.median([e["range_m"] for e in pe.values()])) if pe else float("nan"),
                    "worst_range_cm": 100 * float(np.max([e["range_m"] for e in pe.values()])) if pe else float("nan"),
                    "azimuth_deg": float(np.median([e["azimuth_deg"] for e in pe.values()])) if pe else float("nan"),
                    "elevation_deg": float(np.median([e["elevation_deg"] for e in pe.values()])) if pe else float("nan"),
                    "centre_range_cm": 100 * float(np.median([e["range_m"] for e in pc.values()])) if pc else float("nan"),
                    "usable": float(ok.mean()), "unseen_accuracy": acc, **m})
    return out
