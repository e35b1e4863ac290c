"""A recorded gesture instance as the radar would see it from farther away (the radar equation).

The power received from a reflector falls as R^-4 (P_r = P_t G^2 lambda^2 sigma / ((4 pi)^3 R^4)), so
the same gesture made at R' instead of R reaches the radar with every reflection's SNR lower by

    L = 40 log10(R' / R)  dB                                                        (radar equation)

and the detector, whose threshold does not move, reports only the reflections still above it. What
goes first is the dim: the weakly reflecting parts of the arm and the slow start and end of the
motion, so the instance also gets shorter, as the far recordings of mHomeGes are.

:func:`attenuate` applies ``L`` to one instance: every point's SNR drops by ``L`` and its amplitude
(a voltage, :mod:`waveman.radar.dsp`) by ``L / 2``, the points under the threshold are removed, and
the frames before the first and after the last frame with a point left are cut, as the recordings'
segmentation cuts repetitions at runs of empty frames. The threshold is by default the lowest SNR
in the instance (the detector's own is at most that).

On mHomeGes the recorded far clouds hold more points, and brighter ones, than this predicts from
the near ones: an attenuated instance is a thinning ordered by brightness, not a copy of a far
recording (docs/tried.md, "farther views").
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from ..radar.pointcloud import PointCloud


def loss_db(range_m: float, farther_m: float) -> float:
    """The SNR loss (dB) of moving a reflector from ``range_m`` to ``farther_m``: 40 log10(R'/R)."""
    if not (range_m > 0 and farther_m > 0):
        raise ValueError(f"loss_db: ranges must be > 0, got {range_m} and {farther_m}")
    return 40.0 * float(np.log10(farther_m / range_m))


def attenuate(frames: Sequence[PointCloud], loss: float, floor_db: float | None = None) -> list[PointCloud]:
    """``frames`` with every reflection ``loss`` dB weaker: the points whose SNR falls under
    ``floor_db`` (default: the lowest SNR in the instance) are removed, and the frames outside the
    first..last frame with a point left are cut. An empty list when nothing is left.

    ``loss`` must be finite and >= 0 (a nearer view would need reflections the radar never reported).
    """
    if not np.isfinite(loss) or loss < 0:
        raise ValueError(f"attenuate: loss must be a finite number of dB >= 0, got {loss}")
    frames = list(frames)
    if floor_db is None:
        snr = [f.snr[np.isfinite(f.snr)] for f in frames]
        snr = np.concatenate(snr) if snr else np.zeros(0)
        if not snr.size:
            return []
        floor_db = float(snr.min())
    scale = np.float32(10.0 ** (-loss / 20.0))  # amplitude: the square root of the power
    out = []
    for f in frames:
        g = f.select(f.snr - np.float32(loss) >= np.float32(floor_db) - np.float32(1e-4))
        out.append(replace(g, amplitude=g.amplitude * scale, snr=g.snr - np.float32(loss)))
    lit = [i for i, f in enumerate(out) if len(f)]
    return out[lit[0]:lit[-1] + 1] if lit else []
