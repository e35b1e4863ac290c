"""Inputs referenced to their session: the SNR gain control and the session mean, over a whole
session (offline, :mod:`waveman.train.adapt`) or running over what a session has shown so far
(online, :class:`RunningSession`, served by :mod:`waveman.runtime.adapt`).

A *session* is one person at one place. Two statistics of a session are common to every gesture
in it and are taken out of each input:

- the **SNR reference** (channel ST, ``FeatureConfig.snr_reference="session"``): the session's
  pooled SNR histogram sets the gain, so the :data:`SNR_REFERENCE_QUANTILE` of it falls in the
  middle bin of the window (:func:`snr_shift`);
- the **session mean input**: subtracted, so the classifier sees how a gesture differs from the
  session's average gesture (:func:`centre_sessions`).
"""

from __future__ import annotations

from collections import deque

import numpy as np

#: The SNR quantile of a session that :func:`reference_snr` puts at the centre of the ST window.
#: An upper quantile, not the median: detection cuts the low end of a far session's SNR
#: distribution at its threshold, which would bias a median upwards.
SNR_REFERENCE_QUANTILE = 0.9


def snr_shift(pooled: np.ndarray, quantile: float = SNR_REFERENCE_QUANTILE) -> int:
    """Bins to move an SNR axis of ``len(pooled)`` bins so the ``quantile`` of the pooled histogram
    ``pooled`` (H,) falls in bin ``H // 2`` (positive: towards higher SNR); 0 for an empty histogram."""
    pooled = np.asarray(pooled, np.float64)
    total = pooled.sum()
    if not total > 0:
        return 0
    return len(pooled) // 2 - int(np.searchsorted(np.cumsum(pooled) / total, quantile))


def shift_snr(block: np.ndarray, k: int, axis: int) -> np.ndarray:
    """``block`` moved ``k`` bins along ``axis``; bins moved in from outside the window are empty."""
    out = np.roll(block, k, axis=axis)
    idx = [slice(None)] * out.ndim
    if k > 0:
        idx[axis] = slice(None, k)
        out[tuple(idx)] = 0
    elif k < 0:
        idx[axis] = slice(k, None)
        out[tuple(idx)] = 0
    return out


def reference_snr(x: np.ndarray, sessions: np.ndarray, channel: int,
                  quantile: float = SNR_REFERENCE_QUANTILE) -> tuple[np.ndarray, dict[str, int]]:
    """``x`` (N, C, H, T) with channel ``channel`` (the ST spectrograms) of each session shifted
    along its SNR bins by :func:`snr_shift` of the session's pooled SNR histogram (the sum over its
    rows and time steps): a gain control per session. Returns the new array and the shift of each
    session in bins."""
    out = np.array(x, np.float32, copy=True)
    shifts: dict[str, int] = {}
    sessions = np.asarray(sessions, dtype=object)
    for s in np.unique(sessions):
        rows = np.flatnonzero(sessions == s)
        k = shifts[str(s)] = snr_shift(out[rows, channel].sum(axis=(0, 2), dtype=np.float64), quantile)
        out[rows, channel] = shift_snr(out[rows, channel], k, axis=1)
    return out, shifts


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


class RunningSession:
    """One session's statistics over the inputs it has shown so far, for answering causally.

    The session keeps its last ``capacity`` raw inputs (bounded memory) and reads both statistics
    of the module docstring from them, each shrunk towards the training set's by ``prior_rows``
    pseudo-rows (a conjugate prior: with n inputs seen, the prior weighs ``prior_rows / (prior_rows + n)``)::

        pooled SNR histogram  h = prior_rows * h_train + sum_i h_i
        session mean          m = (prior_rows * m_train + sum_i (ref(x_i) - mu_{y_i})) / (prior_rows + n)

    where ``ref`` is the SNR reference of ``h``. Offline, a session's mean is taken over every
    gesture alike; a person met online may repeat one gesture many times, whose mean would then
    take the gesture itself out. So each input counts as its class template ``mu_y`` (the training
    rows of class y, centred on their sessions, averaged) plus the session's offset, with y the
    class it was answered as: ``x_i - mu_{y_i}`` estimates the session mean whatever mix of gestures
    the session has shown. Without class templates (``class_means=None``) ``mu`` is zero. A session
    that has seen nothing answers with the training statistics alone.

    Parameters
    ----------
    prior_mean
        (C, H, T) the mean referenced training input.
    prior_snr
        (H,) the mean per-row SNR histogram (channel ``snr_channel`` summed over time) of the raw
        training inputs, or None without a session-referenced SNR channel.
    snr_channel
        The index of channel ST, or None.
    class_means
        (K, C, H, T) the class templates ``mu``, or None.
    """

    def __init__(self, prior_mean: np.ndarray, prior_snr: np.ndarray | None, snr_channel: int | None,
                 prior_rows: float, capacity: int, class_means: np.ndarray | None = None):
        if capacity < 1 or not prior_rows > 0:
            raise ValueError(f"RunningSession: capacity >= 1 and prior_rows > 0, got {capacity}, {prior_rows}")
        if (prior_snr is None) != (snr_channel is None):
            raise ValueError("RunningSession: a prior SNR histogram goes with an SNR channel")
        self.prior_mean = np.asarray(prior_mean, np.float32)
        self.prior_snr = None if prior_snr is None else np.asarray(prior_snr, np.float64)
        self.snr_channel, self.prior_rows = snr_channel, float(prior_rows)
        self.class_means = None if class_means is None else np.asarray(class_means, np.float32)
        if self.class_means is not None and self.class_means.shape[1:] != self.prior_mean.shape:
            raise ValueError(f"RunningSession: class means of shape {self.class_means.shape[1:]}, inputs "
                             f"{self.prior_mean.shape}")
        self.inputs: deque[np.ndarray] = deque(maxlen=int(capacity))
        self.labels: deque[int | None] = deque(maxlen=int(capacity))
        # running sums over the remembered inputs: a decision costs one input, not the window
        self._sum = np.zeros(self.prior_mean.shape, np.float64)
        self._templates = np.zeros(self.prior_mean.shape, np.float64)
        self._pooled = None if prior_snr is None else np.zeros(len(self.prior_snr), np.float64)

    def __len__(self) -> int:
        return len(self.inputs)

    def _hist(self, x: np.ndarray) -> np.ndarray:
        return x[self.snr_channel].sum(axis=1, dtype=np.float64)

    def _template(self, label: int | None) -> np.ndarray | float:
        return 0.0 if self.class_means is None or label is None else self.class_means[label]

    def add(self, x: np.ndarray, label: int | None = None) -> None:
        """Remember one raw input (C, H, T) answered as class index ``label`` (None: unknown); the
        oldest is forgotten beyond ``capacity``."""
        x = np.asarray(x, np.float32)
        if x.shape != self.prior_mean.shape:
            raise ValueError(f"RunningSession: input of shape {x.shape}, expected {self.prior_mean.shape}")
        if len(self.inputs) == self.inputs.maxlen:
            old = self.inputs[0]
            self._sum -= old
            self._templates -= self._template(self.labels[0])
            if self._pooled is not None:
                self._pooled -= self._hist(old)
        self.inputs.append(x)
        self.labels.append(label)
        self._sum += x
        self._templates += self._template(label)
        if self._pooled is not None:
            self._pooled += self._hist(x)

    def relabel(self, labels) -> None:
        """Replace the classes the remembered inputs count as (oldest first), e.g. answered again
        with the session's current statistics."""
        labels = list(labels)
        if len(labels) != len(self.inputs):
            raise ValueError(f"RunningSession.relabel: {len(labels)} labels for {len(self.inputs)} inputs")
        self.labels = deque(labels, maxlen=self.inputs.maxlen)
        self._templates = np.zeros(self.prior_mean.shape, np.float64)
        for label in labels:
            self._templates += self._template(label)

    def _totals(self, extra: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, int]:
        """(sum of raw inputs, sum of their class templates, pooled SNR histogram, count) of the window,
        with ``extra`` counted (its class unknown: no template)."""
        total, templates, pooled, n = self._sum, self._templates, self._pooled, len(self.inputs)
        if extra is not None:
            extra = np.asarray(extra, np.float32)
            total, n = total + extra, n + 1
            pooled = None if pooled is None else pooled + self._hist(extra)
            if len(self.inputs) == self.inputs.maxlen:  # the oldest would make room
                old = self.inputs[0]
                total, n = total - old, n - 1
                templates = templates - self._template(self.labels[0])
                pooled = None if pooled is None else pooled - self._hist(old)
        return total, templates, pooled, n

    def shift(self, extra: np.ndarray | None = None) -> int:
        """The SNR reference of the session so far (and of input ``extra``, not remembered), in bins
        (0 without an SNR channel)."""
        if self.snr_channel is None:
            return 0
        return snr_shift(self.prior_rows * self.prior_snr + self._totals(extra)[2])

    def reference(self, x: np.ndarray, k: int) -> np.ndarray:
        """``x`` (..., C, H, T) with its SNR channel moved ``k`` bins."""
        x = np.array(x, np.float32, copy=True)
        if self.snr_channel is not None:
            x[..., self.snr_channel, :, :] = shift_snr(x[..., self.snr_channel, :, :], k, axis=-2)
        return x

    def mean(self, k: int, extra: np.ndarray | None = None) -> np.ndarray:
        """The session mean input (C, H, T), referenced by ``k``, with input ``extra`` counted. Every
        remembered input is referenced by the same ``k``, so the mean is the reference of the sum."""
        total, templates, _, n = self._totals(extra)
        total = self.prior_rows * self.prior_mean + self.reference(total, k) - templates
        return (total / (self.prior_rows + n)).astype(np.float32)

    def prepare(self, x: np.ndarray, include: bool = False) -> np.ndarray:
        """``x`` (C, H, T) as the model reads it: referenced, less the session mean. ``include``: with
        ``x`` itself counted in the statistics (a decision on the frames seen so far) but not remembered."""
        extra = x if include else None
        k = self.shift(extra)
        return self.reference(x, k) - self.mean(k, extra)

    def current_mean(self) -> np.ndarray:
        """The session mean input of what the session has remembered, at today's SNR reference."""
        return self.mean(self.shift())

    def prepared_inputs(self) -> np.ndarray:
        """(n, C, H, T) every remembered input, prepared with today's statistics (for AdaBN)."""
        if not self.inputs:
            return np.zeros((0, *self.prior_mean.shape), np.float32)
        return self.prepare(np.stack(self.inputs))
