"""The live range-Doppler view: a decaying 2-D histogram of the points' range and radial velocity.

Each frame adds one count per point to the cell of its (range, velocity); between two frames the
whole map decays by ``0.5 ** (dt / half_life_s)``, ``dt`` being the time between the frames'
timestamps, so a reflector seen in every frame settles at ``1 / (1 - decay)`` counts and one that
vanishes fades to half in ``half_life_s``. The map is built from the point clouds, not from the
radar's FFT: it shows what the detector kept, the way a radar engineer reads a range-Doppler map.
"""

from __future__ import annotations

import base64
import math
from dataclasses import asdict, dataclass

import numpy as np

from ..configio import ConfigError
from ..radar.pointcloud import PointCloud

#: Defaults of the view (``waveman dashboard --rd-half-life-s`` sets the half-life).
RANGE_BINS = 64
VELOCITY_BINS = 64
HALF_LIFE_S = 0.5


@dataclass(frozen=True)
class RangeDopplerConfig:
    """Axes and memory of the range-Doppler view.

    Parameters
    ----------
    max_range_m
        Range axis 0 .. ``max_range_m`` (default: the radar's unambiguous range).
    max_velocity_mps
        Doppler axis -``max_velocity_mps`` .. +``max_velocity_mps`` (default: the radar's
        unambiguous velocity); negative = approaching.
    range_bins, velocity_bins
        Cells along each axis.
    half_life_s
        Time in which the map of a vanished reflector falls to half; 0 shows the current frame only.
    """

    max_range_m: float
    max_velocity_mps: float
    range_bins: int = RANGE_BINS
    velocity_bins: int = VELOCITY_BINS
    half_life_s: float = HALF_LIFE_S

    def __post_init__(self) -> None:
        for name in ("max_range_m", "max_velocity_mps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"range_doppler.{name}: must be a finite number > 0, got {v!r}")
        for name in ("range_bins", "velocity_bins"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not 2 <= v <= 512:
                raise ConfigError(f"range_doppler.{name}: must be an integer in 2..512, got {v!r}")
        h = self.half_life_s
        if not (isinstance(h, (int, float)) and math.isfinite(h) and 0 <= h <= 60):
            raise ConfigError(f"range_doppler.half_life_s: must be in 0..60 s, got {h!r}")

    @classmethod
    def for_radar(cls, radar, **overrides) -> "RangeDopplerConfig":
        """The radar's unambiguous range and velocity as the axes (``radar``: a RadarConfig)."""
        return cls(**{"max_range_m": float(radar.max_range), "max_velocity_mps": float(radar.max_velocity),
                      **overrides})

    def to_dict(self) -> dict:
        return asdict(self)


class RangeDopplerMap:
    """The decaying histogram; ``push(frame)`` updates it, ``message()`` is its JSON for the page.

    Rows are range bins (0 m first), columns velocity bins (most negative first).
    """

    def __init__(self, config: RangeDopplerConfig):
        self.config = config
        self.counts = np.zeros((config.range_bins, config.velocity_bins))
        self._last_t: float | None = None
        #: points of the last frame outside the axes (not drawn)
        self.outside = 0

    def decay(self, dt_s: float) -> float:
        """The factor the map is multiplied by across ``dt_s`` seconds."""
        if self.config.half_life_s == 0:
            return 0.0
        return 0.5 ** (max(dt_s, 0.0) / self.config.half_life_s)

    def push(self, frame: PointCloud) -> None:
        t = float(frame.timestamp)
        if self._last_t is not None:
            # a source that restarts (a replay looping) steps back in time: treat it as one frame
            dt = t - self._last_t if t >= self._last_t else 0.0
            self.counts *= self.decay(dt)
        self._last_t = t
        c = self.config
        r = np.asarray(frame.range, dtype=np.float64)
        v = np.asarray(frame.velocity, dtype=np.float64)
        # cell indices directly (a bincount is ~20x faster than np.histogram2d at 600 points);
        # the top edges belong to the last cells, as in a histogram
        ok = (r >= 0.0) & (r <= c.max_range_m) & (np.abs(v) <= c.max_velocity_mps)  # also drops NaN
        ri = np.minimum((r[ok] * (c.range_bins / c.max_range_m)).astype(np.int64), c.range_bins - 1)
        vi = np.minimum(((v[ok] + c.max_velocity_mps) * (c.velocity_bins / (2 * c.max_velocity_mps)))
                        .astype(np.int64), c.velocity_bins - 1)
        self.outside = int(len(r) - np.count_nonzero(ok))
        self.counts += np.bincount(ri * c.velocity_bins + vi, minlength=self.counts.size).reshape(self.counts.shape)

    def message(self) -> dict:
        """``peak`` (counts of the fullest cell) and ``b64``: the map as row-major uint8, 255 = peak,
        on a log scale (``log1p(counts) / log1p(peak)``) so a hand's few points show beside a torso."""
        peak = float(self.counts.max())
        if peak > 0:
            q = np.round(255.0 * np.log1p(self.counts) / math.log1p(peak)).astype(np.uint8)
        else:
            q = np.zeros(self.counts.shape, dtype=np.uint8)
        return {"peak": peak, "outside": self.outside, "b64": base64.b64encode(q.tobytes()).decode("ascii")}
