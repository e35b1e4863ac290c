"""Answers of a trained model: class probabilities, decisions, and the scored evaluation of a
test split with the test-time adaptation of :mod:`waveman.train.adapt`."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch

from ..features.featurize import FeatureSet, extract_features, is_reject
from ..labels import NONE
from .adapt import (SELF_TRAIN_ANCHORS, SELF_TRAIN_LR_SCALE, SELF_TRAINING_MODES, adapt_batchnorm, centre_sessions,
                    propagate, reference_features, self_train_pooled, session_ids)
from .enhancer import apply_enhancer


def resolve_device(device: str | None) -> str:
    if device in (None, "auto"):
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {device!r}: CUDA is not available on this machine")
    return device


def index_rows(idx, n: int, name: str) -> np.ndarray:
    """``idx`` as int64 row indices into ``n`` rows (negative ones wrapped); ValueError when out of range."""
    idx = np.asarray(idx if idx is not None else [], dtype=np.int64).reshape(-1)
    if idx.size and (idx.min() < -n or idx.max() >= n):
        raise ValueError(f"{name}: indices out of range for {n} samples")
    return idx % n if n else idx


@torch.no_grad()
def predict_proba(model: torch.nn.Module, x: np.ndarray, batch_size: int = 1024, device: str = "cpu") -> np.ndarray:
    model = model.to(device).eval()
    out = []
    for i in range(0, len(x), batch_size):
        xb = torch.from_numpy(np.ascontiguousarray(x[i:i + batch_size])).to(device)
        out.append(torch.softmax(model(xb), 1).cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, 0), np.float32)


def decide(prob: np.ndarray, usable: np.ndarray, classes: Sequence[str], threshold: float) -> np.ndarray:
    """Label strings: argmax class, or ``"none"`` when unusable or below the confidence threshold."""
    pred = np.full(len(prob), NONE, dtype=object)
    if len(prob):
        k = prob.argmax(1)
        ok = usable & (prob.max(1) >= threshold)
        pred[ok] = np.asarray(classes, dtype=object)[k[ok]]
    return pred


def evaluate(result, data, idx, *, x: np.ndarray | None = None, device: str | None = "auto",
             group_by: Sequence[str] = ("position",), sessions=None, teacher: np.ndarray | None = None) -> dict[str, Any]:
    """Accuracy of ``result`` on rows ``idx`` of ``data`` (a FeatureSet featurised with
    ``result.spec``): ``accuracy``, ``per_<column>`` accuracy dicts, ``reject_rate`` (fraction of
    reject samples answered ``"none"``), ``gesture_accuracy`` and ``predictions`` arrays.

    ``x`` overrides the inputs (already enhanced, and referenced where the spec's ``snr_reference`` asks);
    otherwise the enhancer and the referencing are applied here.
    Unusable rows are predicted ``"none"`` (wrong for a gesture, right for a reject motion).
    With an ``adapt`` mode the rows of each session in ``idx`` are centred on their own mean and
    classified with BatchNorm statistics re-estimated on them (``sessions``: one id per row of ``data``;
    ``adapt="online"`` stops there: the whole session's statistics, which the runtime approaches causally);
    ``adapt="self-pooled"`` classifies them with one copy self-trained on all of them
    (:func:`~waveman.train.adapt.self_train_pooled`), using :data:`~waveman.train.adapt.SELF_TRAIN_ANCHORS` centred training rows as the labelled anchors.
    ``adapt="co-pooled"`` is ``"self-pooled"`` with pseudo-labels from the product of the model's answers
    and ``teacher`` (required): another model's probabilities for the rows ``idx``, columns in the order of
    ``result.classes``; a row the teacher could not use (all zeros) is labelled by the model alone.
    With ``propagate_k``, the adapted answers of every session are then smoothed over the session's
    nearest neighbours (:func:`~waveman.train.adapt.propagate`, on the centred inputs the model read).
    """
    fs = data if isinstance(data, FeatureSet) else extract_features(data, result.spec)
    if x is None:  # fit passes inputs it has referenced already
        fs = reference_features(fs, sessions)
    dev = resolve_device(device)
    idx = index_rows(idx, len(fs), "idx")
    if idx.size == 0:
        raise ValueError("evaluate: empty index")
    xs = (x if x is not None else fs.x)[idx]
    usable = fs.usable[idx]
    if x is None and result.enhancer is not None and usable.any():
        xs = xs.copy()
        xs[usable] = apply_enhancer(result.enhancer, xs[usable], device=dev)
    prob = np.zeros((len(idx), len(result.classes)), np.float32)
    cfg = result.config
    if (cfg.adapt == "co-pooled") != (teacher is not None):
        raise ValueError("evaluate: a teacher's probabilities go with adapt='co-pooled', and it needs them")
    if teacher is not None:
        teacher = np.asarray(teacher, np.float64)
        if teacher.shape != prob.shape:
            raise ValueError(f"evaluate: teacher has shape {teacher.shape}, expected {prob.shape} (rows, classes)")
        teacher = np.where(teacher.sum(1, keepdims=True) > 0, teacher, 1.0)
    if cfg.adapt != "none":
        sess_all = session_ids(sessions, len(fs))
        sess = sess_all[idx]
        xs = centre_sessions(xs, sess, usable)
        names = np.unique(sess[usable])
        pooled = result.model
        if cfg.adapt in SELF_TRAINING_MODES:
            ax, ay = _anchors(result, fs, x, sess_all, dev)
            tune = dict(lr=cfg.lr * SELF_TRAIN_LR_SCALE, batch_size=cfg.batch_size,
                        label_smoothing=cfg.label_smoothing, keep=cfg.self_train_keep,
                        epochs=cfg.self_train_epochs, device=dev)
            priors = None if teacher is None else [teacher[usable & (sess == s)] for s in names]
            pooled = self_train_pooled(result.model, [xs[usable & (sess == s)] for s in names], ax, ay,
                                       seed=cfg.seed, **tune, priors=priors)
        for s in names:
            rows = usable & (sess == s)
            m = adapt_batchnorm(pooled, xs[rows], device=dev)
            prob[rows] = predict_proba(m, xs[rows], device=dev)
        if cfg.propagate_k and usable.any():
            prob[usable] = propagate(prob[usable], xs[usable], sess[usable], cfg.propagate_k, cfg.propagate_alpha)
    elif usable.any():
        prob[usable] = predict_proba(result.model, xs[usable], device=dev)
    pred = decide(prob, usable, result.classes, result.config.confidence_threshold)
    true = np.asarray([str(v) for v in fs.labels[idx]], dtype=object)
    correct = pred == true
    rej = is_reject(true)
    out: dict[str, Any] = {"accuracy": float(correct.mean()), "num": int(idx.size),
                           "usable_fraction": float(usable.mean())}
    out["gesture_accuracy"] = float(correct[~rej].mean()) if (~rej).any() else float("nan")
    out["reject_rate"] = float((pred[rej] == NONE).mean()) if rej.any() else float("nan")
    for col in group_by:
        if col in fs.meta:
            vals = np.asarray([str(v) for v in fs.meta[col][idx]])
            out[f"per_{col}"] = {str(v): float(correct[(vals == v) & ~rej].mean()) for v in sorted(set(vals[~rej]))}
    out["predictions"] = {"index": idx, "true": true, "pred": pred, "prob": prob, "usable": usable}
    return out


def _anchors(result, fs: FeatureSet, x: np.ndarray | None, sessions: np.ndarray,
             dev: str) -> tuple[np.ndarray, np.ndarray]:
    """The labelled rows self-training mixes in: up to SELF_TRAIN_ANCHORS of the training rows (a fixed
    draw per seed), enhanced and centred on their sessions exactly as in training."""
    tr = np.asarray(result.train_idx, np.int64)
    if x is None:
        xt = fs.x[tr].copy()
        if result.enhancer is not None:
            xt = apply_enhancer(result.enhancer, xt, device=dev)
    else:
        xt = x[tr]
    xt = centre_sessions(xt, sessions[tr])
    pick = np.sort(np.random.default_rng(result.config.seed).permutation(len(tr))[:SELF_TRAIN_ANCHORS])
    cls_of = {c: i for i, c in enumerate(result.classes)}
    return xt[pick], np.array([cls_of[str(v)] for v in fs.labels[tr[pick]]], np.int64)
