"""Two gestures a model confuses, told apart within each session by their brightness.

For mHomeGes, lift and up: the aligned model's most confused pair, and lift is the brighter of the
two in every training session (docs/mhomeges.md, "Lift and up told apart by brightness"). The
brightness of an instance is the mean SNR of its points (:func:`brightness`); its level is set by
the session's link budget, so only its order within a session is used: each test session's rows
answered as one of the pair are split by a two-Gaussian mixture on it
(:func:`waveman.train.adapt.split_pair`, via :func:`split_answers`), applied to saved answers when
scoring, with no retraining. :func:`brightness_order` checks the order on the training sessions.
Measured: +1.4 points on the participants never trained on with U813 and U816 held out, -0.6 with
U806 and U810 held out; so ``waveman evaluate cross-distance --brightness-split`` is off by default.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

#: The file under ``out/features`` that caches :func:`brightness` (one per dataset).
BRIGHTNESS_CACHE = "brightness-{sha}.npy"


def brightness(ds, cache_dir: str | Path | None = None, sha256: str | None = None) -> np.ndarray:
    """The brightness of every instance of ``ds``: the mean SNR (dB) of all its points, NaN for an
    instance without points. Cached in ``cache_dir`` (:data:`BRIGHTNESS_CACHE`, named by the dataset's
    ``sha256``, computed when not given)."""
    path = None if cache_dir is None else Path(cache_dir) / BRIGHTNESS_CACHE.format(sha=(sha256 or ds.sha256())[:16])
    if path is not None and path.exists():
        return np.load(path)
    b = np.full(len(ds), np.nan)
    for i in range(len(ds)):
        snr = np.concatenate([f.snr for f in ds[i].frames] or [np.zeros(0)])
        if snr.size:
            b[i] = snr.mean(dtype=np.float64)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, b)
    return b


def brightness_order(gestures: np.ndarray, sessions: np.ndarray, bright: np.ndarray, rows: np.ndarray,
                     pair: Sequence[str], min_each: int = 3) -> dict[str, Any]:
    """How the two gestures of ``pair`` (brighter, dimmer) compare in brightness within each session of
    ``rows`` (the training rows, whose labels training reads anyway): Cohen's d of every session with
    at least ``min_each`` instances of both, and in how many it is positive."""
    sess, g, b = np.asarray(sessions, dtype=object)[rows], np.asarray(gestures).astype(str)[rows], bright[rows]
    d = []
    for s in np.unique(sess):
        hi, lo = b[(sess == s) & (g == pair[0])], b[(sess == s) & (g == pair[1])]
        hi, lo = hi[np.isfinite(hi)], lo[np.isfinite(lo)]
        if hi.size >= min_each and lo.size >= min_each:
            d.append(float((hi.mean() - lo.mean()) / np.sqrt((hi.var() + lo.var()) / 2 + 1e-12)))
    return {"pair": list(pair), "training_sessions": len(d), "brighter_in": int(np.sum(np.asarray(d) > 0)),
            "d_min": min(d) if d else None, "d_median": float(np.median(d)) if d else None}


def split_answers(a: dict[str, np.ndarray], bright: np.ndarray, sess: np.ndarray,
                  pair: Sequence[str]) -> dict[str, np.ndarray]:
    """Saved answers ``a`` (:func:`waveman.evaluate.crossdistance.answers` or ``fuse``) with the two gestures of ``pair`` (brighter,
    dimmer) told apart within each session by the instances' brightness (:func:`brightness`,
    :func:`waveman.train.adapt.split_pair`); unusable rows keep their answer."""
    from ..train import adapt

    classes = [str(c) for c in a["classes"]]
    idx, usable = np.asarray(a["index"], np.int64), np.asarray(a["usable"], bool)
    prob = np.asarray(a["prob"], np.float32).copy()
    prob[usable] = adapt.split_pair(prob[usable], bright[idx][usable], sess[idx][usable], classes.index(pair[0]),
                                    classes.index(pair[1]), min_rows=adapt.SPLIT_MIN_ROWS)
    pred = np.where(usable, np.asarray(a["classes"])[np.argmax(prob, axis=1)], a["pred"])
    return {**a, "prob": prob, "pred": pred}
