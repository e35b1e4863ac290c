"""Unsupervised per-session adaptation (``TrainConfig.adapt = "session"``), used when testing.

A *session* is one person recorded at one place: for mHomeGes, one participant at one distance
(one folder of the recordings). Much of what differs between the sessions of one data set is
common to every gesture in the session: radar height and tilt (the participants' median point
height ranges from -0.33 m to +0.57 m), the viewing angle, which changes every radial velocity,
and the point density. Two unsupervised steps take that common part out. Neither uses a label of
the session it adapts to.

1. **Session centring** (:func:`centre_sessions`): every input has its session's mean input
   subtracted, so the classifier sees how a gesture differs from that session's average gesture.
   Training rows are centred with their own session's mean too.
2. **AdaBN** (:func:`adapt_batchnorm`; Li et al., "Revisiting Batch Normalization for Practical
   Domain Adaptation", ICLR-W 2017): the BatchNorm statistics of the trained model are
   re-estimated on the session's inputs before the session is classified. The weights stay as
   trained.

Assumption: the rows of a session cover the gestures about evenly (in mHomeGes every person
recorded every gesture at every distance). On a session of one gesture, centring would remove
the gesture itself. A deployment would keep a running mean per user and place instead.
"""

from __future__ import annotations

import copy
from typing import Sequence

import numpy as np
import torch
from torch import nn

ADAPT_MODES = ("none", "session")


def session_ids(sessions: Sequence, n: int) -> np.ndarray:
    """``sessions`` as an array of ``n`` strings; a clear error when it is missing or the wrong length."""
    if sessions is None:
        raise ValueError("adapt='session' needs the session of every row (sessions=...)")
    s = np.asarray([str(v) for v in sessions], dtype=object)
    if len(s) != n:
        raise ValueError(f"sessions: {len(s)} entries for {n} rows")
    return s


def session_means(x: np.ndarray, sessions: np.ndarray, usable: np.ndarray | None = None) -> np.ndarray:
    """(N, ...) float32: row i holds the mean of its session's usable rows (zeros for a session
    without any)."""
    sessions = np.asarray(sessions, dtype=object)
    ok = np.ones(len(x), bool) if usable is None else np.asarray(usable, bool)
    out = np.zeros(np.shape(x), np.float32)
    for s in np.unique(sessions):
        rows = sessions == s
        good = rows & ok
        if good.any():
            out[rows] = x[good].mean(axis=0, dtype=np.float64).astype(np.float32)
    return out


def centre_sessions(x: np.ndarray, sessions: np.ndarray, usable: np.ndarray | None = None) -> np.ndarray:
    """``x`` (N, ...) with each row's session mean subtracted (a new array).

    The mean of a session is taken over its usable rows. Unusable rows are centred like the others,
    but they never reach the classifier.
    """
    return np.asarray(x, np.float32) - session_means(x, sessions, usable)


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
