"""Unsupervised test-time adaptation to the test sessions (``TrainConfig.adapt``: ``"self-pooled"``,
``"co-pooled"``; ``"online"`` trains the same session-centred way and stops at steps 1-2, which the
runtime keeps causally, :mod:`waveman.runtime.adapt`).

A *session* is one person recorded at one place: for mHomeGes, one participant at one distance
(one folder of the recordings). Much of what differs between the sessions of one data set is
common to every gesture in the session: radar height and tilt (the participants' median point
height ranges from -0.33 m to +0.57 m), the viewing angle, which changes every radial velocity,
and the point density. The steps below take that common part out and adapt the decision
boundaries to the sessions. None uses a label of the session it adapts to.

1. **Session centring** (:func:`centre_sessions`): every input has its session's mean input
   subtracted, so the classifier sees how a gesture differs from that session's average gesture.
   Training rows are centred with their own session's mean too.
2. **AdaBN** (:func:`adapt_batchnorm`; Li et al., "Revisiting Batch Normalization for Practical
   Domain Adaptation", ICLR-W 2017): the BatchNorm statistics of the trained model are
   re-estimated on the session's inputs before the session is classified.
3. **Pooled self-training** (``adapt="self-pooled"``, :func:`self_train_pooled`): every session's
   AdaBN answers are made class-balanced by Sinkhorn-Knopp scaling (:func:`balanced_assignment`;
   the balanced pseudo-labels of Asano et al., ICLR 2020), the most confident share of each class
   is kept (:func:`confident_pseudo_labels`), the pseudo-labels of all sessions are pooled, and a
   copy of the model is fine-tuned on them together with labelled training rows (the anchors,
   which keep it from drifting), in two rounds; each session is then answered by that copy after
   AdaBN on the session. That needs the whole test set before any answer: the setting of
   unsupervised domain adaptation, not of a robot meeting one new person.
4. **Co-training** (``adapt="co-pooled"``; Blum and Mitchell, COLT 1998): pooled self-training whose
   pseudo-labels come from the product of the model's AdaBN probabilities and a second model's
   probabilities for the same rows (the *teacher*: another view of the same recordings, e.g. the
   raw pipeline beside the aligned one). Where the two views err differently the product labels
   better than either, and the fine-tuned copy, which still answers alone, learns from those labels.
5. **Neighbourhood smoothing** (``TrainConfig.propagate_k``, with either mode; :func:`propagate`):
   the answers of each session are smoothed over the session's nearest neighbours in input space,
   one step of label propagation.

Before any of them, a model whose features hold the SNR-time channel with
``FeatureConfig.snr_reference = "session"`` has that channel referenced to its session
(:func:`reference_snr`, in training and in testing, whatever ``adapt`` is): the SNR of a point
carries the reflectivity of what moves, but its level is set by the session's link budget
(range, the person, the radar's gain).

Assumption: the rows of a session cover the gestures about evenly (in mHomeGes every person
recorded every gesture at every distance). On a session of one gesture, centring would remove
the gesture itself, and the balanced assignment would spread it over every class. Every step is
transductive: a session is answered after all of its recordings are in.
"""

from __future__ import annotations

import copy
from dataclasses import replace
from typing import Sequence

import numpy as np
import torch
from torch import nn

from ..features.session import (SNR_REFERENCE_QUANTILE, centre_sessions, reference_snr,  # noqa: F401 (re-exported)
                                session_means)

ADAPT_MODES = ("none", "online", "self-pooled", "co-pooled")
#: The modes that self-train (and read ``TrainConfig.self_train_keep`` / ``self_train_epochs``).
SELF_TRAINING_MODES = ("self-pooled", "co-pooled")

#: Self-training (``adapt="self-pooled"`` and ``"co-pooled"``): the share of each class's pseudo-labels
#: kept (the most confident), the fine-tuning epochs, the number of labelled training rows mixed
#: in, and the fine-tuning learning rate as a fraction of the training one. The first two are the
#: defaults of ``TrainConfig.self_train_keep`` and ``self_train_epochs``.
SELF_TRAIN_KEEP = 0.5
SELF_TRAIN_EPOCHS = 3
SELF_TRAIN_ANCHORS = 2000
SELF_TRAIN_LR_SCALE = 0.5
#: Rounds of pooled self-training: each labels with the previous round's copy.
SELF_TRAIN_ROUNDS = 2
#: The labelled training rows an adaptive bundle keeps for the runtime's self-training
#: (``session_prior``'s anchors, :mod:`waveman.runtime.adapt`).
ONLINE_ANCHORS = 500


def session_ids(sessions: Sequence, n: int) -> np.ndarray:
    """``sessions`` as an array of ``n`` strings; a clear error when it is missing or the wrong length."""
    if sessions is None:
        raise ValueError("adapt other than 'none' needs the session of every row (sessions=...)")
    s = np.asarray([str(v) for v in sessions], dtype=object)
    if len(s) != n:
        raise ValueError(f"sessions: {len(s)} entries for {n} rows")
    return s


def reference_features(fs, sessions):
    """FeatureSet ``fs`` with its ST channel referenced to each row's session when its spec asks for it
    (``FeatureConfig.snr_reference="session"``, :func:`reference_snr`); ``fs`` itself otherwise."""
    f = fs.spec.features if fs.spec.kind == "spectrum" else None
    if f is None or f.snr_reference == "none":
        return fs
    if sessions is None:
        raise ValueError("features.snr_reference='session' needs the session of every row (sessions=...)")
    x, _ = reference_snr(fs.x, session_ids(sessions, len(fs)), f.channels.index("ST"))
    return replace(fs, x=x)


@torch.no_grad()
def adapt_batchnorm(model: nn.Module, x: np.ndarray, device: str = "cpu") -> nn.Module:
    """A copy of ``model`` whose BatchNorm running statistics are the statistics of ``x`` (AdaBN).

    ``x`` (one session, a few hundred rows at most) goes through the model as one batch, so every
    BatchNorm layer takes exactly that batch's mean and variance. The model is returned in eval mode;
    a model without BatchNorm, or a session of fewer than two rows (no variance to estimate), comes
    back unchanged, as a copy.
    """
    m = copy.deepcopy(model).to(device)
    bns = [mod for mod in m.modules() if isinstance(mod, nn.modules.batchnorm._BatchNorm)]
    if not bns or len(x) < 2:
        return m.eval()
    for bn in bns:
        bn.reset_running_stats()
        bn.momentum = None
    m.eval()
    for bn in bns:
        bn.train()  # only the BatchNorm layers update; dropout stays off
    m(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)).to(device))
    return m.eval()


@torch.no_grad()
def session_batchnorm(model: nn.Module, x: np.ndarray, prior_rows: float) -> nn.Module:
    """A copy of ``model`` whose BatchNorm statistics are those of ``x`` (n, ...) blended with the
    trained ones, each layer's mean and variance weighted ``n : prior_rows`` (AdaBN with a prior)."""
    m = copy.deepcopy(model)
    bns = [mod for mod in m.modules() if isinstance(mod, nn.modules.batchnorm._BatchNorm)]
    if not bns or len(x) < 2:
        return m.eval()
    trained = [(bn.running_mean.clone(), bn.running_var.clone()) for bn in bns]
    for bn in bns:
        bn.reset_running_stats()
        bn.momentum = None  # a cumulative average: exactly this batch's statistics
    m.eval()
    for bn in bns:
        bn.train()
    m(torch.from_numpy(np.ascontiguousarray(x, np.float32)))
    w = len(x) / (len(x) + prior_rows)
    for bn, (mean0, var0) in zip(bns, trained):
        bn.running_mean.mul_(w).add_((1 - w) * mean0)
        bn.running_var.mul_(w).add_((1 - w) * var0)
        bn.momentum = 0.1
    return m.eval()


def balanced_assignment(prob: np.ndarray, iters: int = 50) -> np.ndarray:
    """``prob`` (N, K) rescaled by Sinkhorn-Knopp iterations until every class holds N/K of the mass
    and every row still sums to 1 (rows and columns alternately normalised; Cuturi, NeurIPS 2013)."""
    q = np.asarray(prob, np.float64) + 1e-12
    n, k = q.shape
    for _ in range(iters):
        q *= (n / k) / q.sum(0, keepdims=True)
        q /= q.sum(1, keepdims=True)
    return q


def confident_pseudo_labels(q: np.ndarray, keep: float = SELF_TRAIN_KEEP) -> tuple[np.ndarray, np.ndarray]:
    """(rows, labels): each row's most likely class under ``q``, keeping for each class the
    ``keep`` share of its rows (at least one) with the highest ``q``."""
    lab = q.argmax(1)
    conf = q[np.arange(len(q)), lab]
    rows = []
    for c in np.unique(lab):
        ic = np.flatnonzero(lab == c)
        rows.append(ic[np.argsort(-conf[ic], kind="stable")[:max(1, int(len(ic) * keep))]])
    rows = np.sort(np.concatenate(rows)) if rows else np.zeros(0, np.int64)
    return rows, lab[rows]


def session_pseudo_labels(model: nn.Module, x: np.ndarray, keep: float = SELF_TRAIN_KEEP,
                          device: str = "cpu", prior: np.ndarray | None = None,
                          balance: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(rows, labels) of one session ``x``: ``model``'s AdaBN answers, made class-balanced, the
    ``keep`` share of each class kept; empty for a session with fewer rows than two per class.
    ``prior`` (rows of ``x``, classes): a teacher's probabilities, multiplied in before balancing
    (co-training). ``balance=False``: the answers as they are (a causal stream, whose gestures need
    not come evenly), from two rows on."""
    none = np.zeros(0, np.int64), np.zeros(0, np.int64)
    if len(x) < 2:
        return none
    with torch.no_grad():
        m = adapt_batchnorm(model, x, device=device)
        prob = torch.softmax(m(torch.from_numpy(np.ascontiguousarray(x, np.float32)).to(device)), 1).cpu().numpy()
    if prior is not None:
        prior = np.asarray(prior, np.float64)
        if prior.shape != prob.shape:
            raise ValueError(f"session_pseudo_labels: prior has shape {prior.shape}, the answers {prob.shape}")
        prob = prob * np.clip(prior, 1e-6, None)
        prob /= prob.sum(1, keepdims=True)
    if not balance:
        return confident_pseudo_labels(prob, keep)
    return none if len(x) < 2 * prob.shape[1] else confident_pseudo_labels(balanced_assignment(prob), keep)


def fine_tune(model: nn.Module, x: np.ndarray, y: np.ndarray, *, lr: float, batch_size: int = 64,
              label_smoothing: float = 0.0, epochs: int = SELF_TRAIN_EPOCHS, seed: int = 0,
              device: str = "cpu") -> nn.Module:
    """A copy of ``model`` trained ``epochs`` more on ``x``/``y`` (Adam at ``lr``); ``model`` is unchanged."""
    xa = torch.from_numpy(np.ascontiguousarray(x, np.float32)).to(device)
    ya = torch.from_numpy(np.asarray(y, np.int64)).to(device)
    m = copy.deepcopy(model).to(device)
    opt = torch.optim.Adam(m.parameters(), lr=lr)
    with torch.random.fork_rng(devices=[]), torch.enable_grad():  # trains even when called under no_grad
        torch.manual_seed(seed)  # dropout masks; the global stream is left as it was
        g = torch.Generator().manual_seed(seed)
        for _ in range(epochs):
            m.train()
            perm = torch.randperm(len(xa), generator=g).to(device)
            for i in range(0, len(xa), batch_size):
                b = perm[i:i + batch_size]
                if b.numel() < 2:  # BatchNorm needs two samples
                    continue
                loss = nn.functional.cross_entropy(m(xa[b]), ya[b], label_smoothing=label_smoothing)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
    return m.eval()


def self_train_pooled(model: nn.Module, sessions: Sequence[np.ndarray], anchor_x: np.ndarray, anchor_y: np.ndarray,
                      *, lr: float, rounds: int = SELF_TRAIN_ROUNDS, batch_size: int = 64, label_smoothing: float = 0.0,
                      epochs: int = SELF_TRAIN_EPOCHS, keep: float = SELF_TRAIN_KEEP, seed: int = 0,
                      device: str = "cpu", priors: Sequence[np.ndarray] | None = None,
                      balance: bool = True) -> nn.Module:
    """One copy of ``model`` fitted to every test session at once (``adapt="self-pooled"``).

    Each round takes every session's balanced, confident pseudo-labels (from that session's AdaBN
    answers of the current copy), pools them, and fine-tunes a fresh copy of ``model`` on the pool
    plus the anchors; the next round labels with that copy. The caller adapts the result to each
    session with AdaBN before it answers. Pooling gives the fine-tuning every session's rows, not
    a few dozen: the copy learns what the new participants share, not one session's quirks.
    ``priors`` (one per session, ``adapt="co-pooled"``): a teacher's probabilities of the session's
    rows, multiplied into every round's answers before the pseudo-labels are drawn.
    ``balance``: :func:`session_pseudo_labels`' (False for the runtime's causal self-training).
    """
    if priors is not None and len(priors) != len(sessions):
        raise ValueError(f"self_train_pooled: {len(priors)} priors for {len(sessions)} sessions")
    cur = model
    for r in range(rounds):
        xs, ys = [anchor_x], [np.asarray(anchor_y, np.int64)]
        for k, x in enumerate(sessions):
            rows, lab = session_pseudo_labels(cur, x, keep, device, None if priors is None else priors[k], balance)
            xs.append(x[rows])
            ys.append(lab.astype(np.int64))
        cur = fine_tune(model, np.concatenate(xs), np.concatenate(ys), lr=lr, batch_size=batch_size,
                        label_smoothing=label_smoothing, epochs=epochs, seed=seed + r, device=device)
    return cur


#: :func:`propagate`: the weight of the neighbours' answers (``TrainConfig.propagate_alpha``).
PROPAGATE_ALPHA = 0.3


def propagate(prob: np.ndarray, x: np.ndarray, sessions: np.ndarray, k: int,
              alpha: float = PROPAGATE_ALPHA) -> np.ndarray:
    """``prob`` (N, K) smoothed within each session over its ``k`` nearest neighbours (step 5 of the
    module docstring): one step of label propagation (Zhou et al., "Learning with local and global
    consistency", NIPS 2003) on the k-nearest-neighbour graph,

        log q_i = (1 - alpha) log p_i + alpha / k * sum_{j in N_k(i)} log p_j,   q_i renormalised,

    where N_k(i) are the other rows of i's session whose inputs ``x`` (N, ...), less the session's
    mean input, have the largest cosine similarity with row i's. A session of fewer than ``k + 1``
    rows uses all its other rows; a session of one row keeps its answer. Returns a new (N, K) float32
    array whose rows sum to 1."""
    prob = np.asarray(prob, np.float64)
    if not (isinstance(k, int) and not isinstance(k, bool) and k >= 1):
        raise ValueError(f"propagate: k must be an integer >= 1, got {k!r}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"propagate: alpha must be in (0, 1), got {alpha}")
    if len(x) != len(prob) or len(sessions) != len(prob):
        raise ValueError(f"propagate: {len(prob)} answers, {len(x)} inputs and {len(sessions)} sessions")
    logp = np.log(np.clip(prob, 1e-6, None))
    out = logp.copy()
    sessions = np.asarray(sessions, dtype=object)
    for s in np.unique(sessions):
        rows = np.flatnonzero(sessions == s)
        if rows.size < 2:
            continue
        f = np.asarray(x[rows], np.float64).reshape(rows.size, -1)
        f = f - f.mean(0)
        f /= np.linalg.norm(f, axis=1, keepdims=True) + 1e-12
        sim = f @ f.T
        np.fill_diagonal(sim, -np.inf)
        kk = min(k, rows.size - 1)
        nb = np.argsort(-sim, axis=1, kind="stable")[:, :kk]
        out[rows] = (1.0 - alpha) * logp[rows] + alpha * logp[rows][nb].mean(1)
    q = np.exp(out - out.max(1, keepdims=True))
    return (q / q.sum(1, keepdims=True)).astype(np.float32)
