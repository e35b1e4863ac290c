"""Multi-domain time-spectrograms of a gesture instance (paper Section III-C).

Each channel is an amplitude-weighted histogram of one point attribute per frame, stacked over
time and resampled to a fixed number of time steps:

====  ===========================  =====================
name  attribute                    bin range field
====  ===========================  =====================
RT    range ``r`` [m]              ``range_m``
DT    radial velocity [m/s]        ``velocity_mps``
HT    azimuth [deg]                ``azimuth_deg``
ET    elevation [deg]              ``elevation_deg``
XT    x (lateral) [m]              ``x_m``
YT    y (boresight) [m]            ``y_m``
ZT    z (vertical) [m]             ``z_m``
ST    SNR [dB]                     ``snr_db``
====  ===========================  =====================

The output of :func:`spectrograms` is float32 ``(C, H, T)``: channel, bin (low to high), time.
Binning is one ``np.bincount`` over flattened (channel, frame, bin) indices for the whole instance,
so the cost is a few numpy calls per instance, not per frame.

Two presets: :meth:`FeatureConfig.preset` ``"aligned"`` (the default; windows around the
canonical frontal position ``(0, y0, 0)`` that :mod:`waveman.features.align` maps every gesture
to) and ``"raw"`` (room-scale windows for pipelines that skip alignment).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal, Sequence

import numpy as np

from ..configio import ConfigError, from_dict, to_dict
from ..radar.pointcloud import FIELDS, PointCloud
from . import table

#: Channel name -> (PointCloud attribute, FeatureConfig range field, factor applied to the attribute).
CHANNELS: dict[str, tuple[str, str, float]] = {
    "RT": ("range", "range_m", 1.0),
    "DT": ("velocity", "velocity_mps", 1.0),
    "HT": ("azimuth", "azimuth_deg", 180.0 / math.pi),
    "ET": ("elevation", "elevation_deg", 180.0 / math.pi),
    "XT": ("x", "x_m", 1.0),
    "YT": ("y", "y_m", 1.0),
    "ZT": ("z", "z_m", 1.0),
    "ST": ("snr", "snr_db", 1.0),
}


@dataclass(frozen=True)
class FeatureConfig:
    """What a spectrogram stack is made of; saved with every model (``to_dict``/``from_dict``).

    ``normalise``: ``"max"`` scales each channel of an instance to peak 1 (removes the absolute
    amplitude, which falls with range), ``"sum"`` to unit sum, ``"none"`` keeps raw weights.
    ``weight``: ``"amplitude"`` (the paper's amplitude-weighted histograms) or ``"count"``.
    ``log_weight``: weights ``log1p(amplitude / mean amplitude)`` instead of the amplitude, which
    tames the few strongest reflectors without discarding amplitude.
    ``snr_reference``: ``"session"`` shifts the ST channel of every session so its SNR level sits
    at the same place (:func:`waveman.features.session.reference_snr`, applied by ``fit`` and
    ``evaluate``, which then need the session of every row, and by the runtime's online
    adaptation over what a session has shown so far); ``"none"`` keeps absolute SNR.
    """

    channels: tuple[str, ...] = ("DT", "XT", "ZT")
    bins: int = 32
    time_steps: int = 32
    range_m: tuple[float, float] = (0.9, 2.1)
    velocity_mps: tuple[float, float] = (-2.5, 2.5)
    azimuth_deg: tuple[float, float] = (-25.0, 25.0)
    elevation_deg: tuple[float, float] = (-25.0, 25.0)
    x_m: tuple[float, float] = (-0.6, 0.6)
    y_m: tuple[float, float] = (0.9, 2.1)
    z_m: tuple[float, float] = (-0.6, 0.6)
    snr_db: tuple[float, float] = (0.0, 32.0)
    normalise: Literal["max", "sum", "none"] = "max"
    weight: Literal["amplitude", "count"] = "count"
    log_weight: bool = True
    snr_reference: Literal["none", "session"] = "none"

    def __post_init__(self) -> None:
        if not isinstance(self.channels, tuple) or not self.channels:
            raise ConfigError("features.channels: need at least one channel")
        for c in self.channels:
            if c not in CHANNELS:
                raise ConfigError(f"features.channels: {c!r} is unknown; allowed: {', '.join(CHANNELS)}")
        if len(set(self.channels)) != len(self.channels):
            raise ConfigError(f"features.channels: duplicate channel in {list(self.channels)}")
        for k in ("bins", "time_steps"):
            v = getattr(self, k)
            if not isinstance(v, int) or isinstance(v, bool) or v < 2:
                raise ConfigError(f"features.{k}: must be an integer >= 2, got {v!r}")
        for _, field, _ in CHANNELS.values():
            lo, hi = getattr(self, field)
            if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
                raise ConfigError(f"features.{field}: need finite low < high, got ({lo}, {hi})")
        if self.normalise not in ("max", "sum", "none"):
            raise ConfigError(f"features.normalise: {self.normalise!r} is not one of max, sum, none")
        if self.snr_reference not in ("none", "session"):
            raise ConfigError(f"features.snr_reference: {self.snr_reference!r} is not one of none, session")
        if self.snr_reference != "none" and "ST" not in self.channels:
            raise ConfigError("features.snr_reference: referencing needs the ST channel")
        if self.weight not in ("amplitude", "count"):
            raise ConfigError(f"features.weight: {self.weight!r} is not one of amplitude, count")

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self.channels), self.bins, self.time_steps)

    def edges(self, channel: str) -> np.ndarray:
        """Bin edges of ``channel`` in its display unit (m, m/s or deg)."""
        lo, hi = getattr(self, CHANNELS[channel][1])
        return np.linspace(lo, hi, self.bins + 1)

    def replace(self, **changes: Any) -> "FeatureConfig":
        return dataclasses.replace(self, **changes)

    @classmethod
    def preset(cls, name: str, reference_distance_m: float = 1.5) -> "FeatureConfig":
        """``"aligned"``: windows of +-0.6 m / +-25 deg about ``(0, y0, 0)``; ``"raw"``: the room
        (range 0-6 m, x +-3 m, z +-1.5 m, angles +-70 deg) at the same number of bins."""
        y0 = float(reference_distance_m)
        if name == "aligned":
            return cls(range_m=(y0 - 0.6, y0 + 0.6), y_m=(y0 - 0.6, y0 + 0.6))
        if name == "raw":
            return cls(range_m=(0.0, 6.0), y_m=(0.0, 6.0), x_m=(-3.0, 3.0), z_m=(-1.5, 1.5),
                       azimuth_deg=(-70.0, 70.0), elevation_deg=(-70.0, 70.0))
        raise ConfigError(f"features preset {name!r} is unknown; allowed: aligned, raw")

    @classmethod
    def from_dict(cls, data: dict[str, Any], section: str = "features") -> "FeatureConfig":
        return from_dict(cls, data, section)

    def to_dict(self) -> dict[str, Any]:
        d = to_dict(self)
        for _, field, _ in CHANNELS.values():
            d[field] = list(getattr(self, field))
        if "ST" not in self.channels:  # keeps the key of every spec made before the SNR channel
            for k in ("snr_db", "snr_reference"):
                if getattr(self, k) == getattr(FeatureConfig, k):
                    del d[k]
        return d


def _table(frames) -> tuple[np.ndarray, np.ndarray]:
    """Flat table of a frame sequence, or of an :class:`~waveman.features.align.Aligned`
    (its ``points``/``offsets``, without building PointCloud frames)."""
    if hasattr(frames, "points") and hasattr(frames, "offsets"):
        return frames.points, frames.offsets
    return table.stack(frames, "spectrograms")


_COLUMN = {name: FIELDS.index(name) for name in FIELDS}


def _weights(amplitude: np.ndarray, config: FeatureConfig) -> np.ndarray:
    if config.weight == "count":
        return np.ones(amplitude.shape, np.float64)
    a = np.maximum(amplitude, 0.0)
    if config.log_weight and a.size:
        mean = a.mean()  # the mean, not the median: a sort would cost more than the binning
        a = np.log1p(a / mean) if mean > 0 else a
    return a


def time_resample(hist: np.ndarray, time_steps: int) -> np.ndarray:
    """Linear interpolation of ``(..., F)`` histograms onto ``time_steps`` equally spaced instants
    spanning the first to the last frame (a 1-frame instance is repeated)."""
    f = hist.shape[-1]
    if f == 1:
        return np.repeat(hist, time_steps, axis=-1)
    s = np.linspace(0.0, f - 1, time_steps)
    i0 = np.minimum(s.astype(np.int64), f - 2)
    w = (s - i0).astype(hist.dtype)
    return hist[..., i0] * (1 - w) + hist[..., i0 + 1] * w


def spectrograms(frames: Sequence[PointCloud], config: FeatureConfig = FeatureConfig()) -> np.ndarray:
    """The instance's time-spectrograms, float32 ``(C, H, T)`` in ``config.channels`` order.

    ``frames`` is a sequence of PointCloud or an ``Aligned`` (its table is used directly).
    Points with a non-finite field (snr aside) are skipped, as are points outside a
    channel's bin range (they are outside its window); frames without points give empty
    columns. Raises ValueError for an empty sequence.
    """
    pts, offsets = _table(frames)
    num_frames = len(offsets) - 1
    frame_of = table.frame_of(offsets)
    finite = np.isfinite(pts[:, :_COLUMN["snr"]]).all(axis=1)  # a point with any non-finite field is skipped
    if not finite.all():
        pts, frame_of = pts[finite], frame_of[finite]
    h, c_n = config.bins, len(config.channels)
    w = _weights(pts[:, _COLUMN["amplitude"]], config)
    idx_parts, w_parts = [], []
    for ci, name in enumerate(config.channels):
        attr, field, factor = CHANNELS[name]
        lo, hi = getattr(config, field)
        v = pts[:, _COLUMN[attr]] * factor if factor != 1.0 else pts[:, _COLUMN[attr]]
        with np.errstate(invalid="ignore"):
            b = np.floor((v - lo) * (h / (hi - lo)))
            ok = (b >= 0) & (b < h)
        idx_parts.append((ci * num_frames + frame_of[ok]) * h + b[ok].astype(np.int64))
        w_parts.append(w[ok])
    idx = np.concatenate(idx_parts)
    hist = np.bincount(idx, weights=np.concatenate(w_parts), minlength=c_n * num_frames * h)
    hist = hist.astype(np.float64, copy=False).reshape(c_n, num_frames, h).transpose(0, 2, 1)  # (C, H, F)
    out = time_resample(hist, config.time_steps)
    if config.normalise != "none":
        scale = out.max(axis=(1, 2), keepdims=True) if config.normalise == "max" else out.sum(axis=(1, 2), keepdims=True)
        out = np.divide(out, scale, out=np.zeros_like(out), where=scale > 0)
    return out.astype(np.float32)


def spectrogram_batch(instances: Sequence[Sequence[PointCloud]], config: FeatureConfig = FeatureConfig()) -> np.ndarray:
    """Stack of :func:`spectrograms`: float32 ``(N, C, H, T)``."""
    out = np.zeros((len(instances),) + config.shape, np.float32)
    for i, frames in enumerate(instances):
        out[i] = spectrograms(frames, config)
    return out
