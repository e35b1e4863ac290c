"""Training-time augmentation of time-spectrogram batches (off unless ``TrainConfig.augment`` is set).

The classifier's input is a stack of per-frame histograms of point attributes, ``(B, C, H, T)``,
with the time axis resampled to span the segmented instance (first to last frame). Each option
changes one physical property of the *gesture* and is applied to the histograms the way that
property change moves them:

- ``scale`` (+-fraction): the gesture's spatial amplitude about its centre (a larger or smaller
  arm movement): the position / angle axes (RT, HT, ET, XT, YT, ZT) are stretched about their
  window centre by ``a ~ U(1 - scale, 1 + scale)``; velocities scale with the amplitude too
  (same duration, longer path), so DT is stretched by ``a`` as well.
- ``speed`` (+-fraction): the gesture performed faster or slower: velocities scale by
  ``s ~ U(1 - speed, 1 + speed)`` (DT stretched by ``s``); the duration changes by ``1/s``, which
  the instance-spanning time axis absorbs.
- ``time_stretch`` (+-fraction) and ``time_shift`` (+-fraction of the window): the segmenter's
  slack around the gesture: the time axis is stretched about its centre by
  ``k ~ U(1 - time_stretch, 1 + time_stretch)`` and shifted; columns moved in from outside are
  empty (no reflection).
- ``offset_m`` (+-metres): an alignment error of the gesture centre, a shift of the x / z / range
  axes by ``U(-offset_m, offset_m)`` (independently per axis).
- ``keep`` ``(low, high)``: point dropout (sparser far-range clouds): every histogram count is
  thinned binomially with a keep probability ``p ~ U(low, high)`` per instance. The counts are
  reconstructed from the instance's density (points per frame): a time column of a count
  histogram holds about ``density`` points.
- ``prob``: the probability that an instance is augmented at all (the others pass unchanged).

The SNR channel (ST) follows none of them: a point's SNR is neither a position nor a speed, so
only the time axis and the point dropout change it.

Axis changes are a bilinear resampling of each channel (zeros outside), after which each channel
keeps its original peak (``normalise`` ``"max"`` / ``"none"``) or sum (``"sum"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import torch
import torch.nn.functional as F

from ..configio import ConfigError, from_dict, to_dict

#: Channel -> (axis kind, spec range field). ``pos`` follows ``scale`` and ``offset_m``; ``vel``
#: follows ``scale`` x ``speed``; ``ang`` follows ``scale`` only.
AXES: dict[str, tuple[str, str]] = {
    "RT": ("pos", "range_m"), "YT": ("pos", "y_m"), "XT": ("pos", "x_m"), "ZT": ("pos", "z_m"),
    "DT": ("vel", "velocity_mps"), "HT": ("ang", "azimuth_deg"), "ET": ("ang", "elevation_deg"),
    "ST": ("level", "snr_db"),
}


@dataclass(frozen=True)
class AugmentConfig:
    """See the module docstring; every default is "off"."""

    scale: float = 0.0
    speed: float = 0.0
    time_stretch: float = 0.0
    time_shift: float = 0.0
    offset_m: float = 0.0
    keep: tuple[float, float] = (1.0, 1.0)
    prob: float = 1.0

    def __post_init__(self) -> None:
        for k in ("scale", "speed", "time_stretch"):
            v = getattr(self, k)
            if not 0.0 <= v < 1.0:
                raise ConfigError(f"train.augment.{k}: must be in [0, 1), got {v}")
        if not 0.0 <= self.time_shift <= 1.0:
            raise ConfigError(f"train.augment.time_shift: must be in [0, 1], got {self.time_shift}")
        if not self.offset_m >= 0.0:
            raise ConfigError(f"train.augment.offset_m: must be >= 0, got {self.offset_m}")
        lo, hi = self.keep
        if not 0.0 < lo <= hi <= 1.0:
            raise ConfigError(f"train.augment.keep: need 0 < low <= high <= 1, got {list(self.keep)}")
        if not 0.0 <= self.prob <= 1.0:
            raise ConfigError(f"train.augment.prob: must be in [0, 1], got {self.prob}")

    @property
    def active(self) -> bool:
        return self.prob > 0 and (self.scale > 0 or self.speed > 0 or self.time_stretch > 0 or self.time_shift > 0
                                  or self.offset_m > 0 or self.keep[0] < 1.0)

    @classmethod
    def from_dict(cls, data: dict[str, Any], section: str = "train.augment") -> "AugmentConfig":
        return from_dict(cls, data, section)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


def _u(gen: torch.Generator, n: int, half: float, centre: float = 1.0) -> torch.Tensor:
    return centre + (2 * torch.rand(n, generator=gen) - 1) * half


class Augmenter:
    """Applies an :class:`AugmentConfig` to batches of spectrograms made with ``features``
    (a :class:`~waveman.features.spectrogram.FeatureConfig`)."""

    def __init__(self, config: AugmentConfig, features, channels: Sequence[str] | None = None):
        self.config = config
        self.features = features
        self.channels = tuple(channels or features.channels)
        unknown = [c for c in self.channels if c not in AXES]
        if unknown:
            raise ConfigError(f"train.augment: channel(s) {unknown} have no known axis; known: {list(AXES)}")
        self.normalise = getattr(features, "normalise", "max")
        self.count_weights = getattr(features, "weight", "count") == "count"

    def __call__(self, x: torch.Tensor, gen: torch.Generator, density: torch.Tensor | None = None) -> torch.Tensor:
        """Augmented copy of ``x`` (B, C, H, T); random numbers from ``gen`` only (CPU generator)."""
        c = self.config
        if not c.active or x.shape[0] == 0:
            return x
        B, C, H, T = x.shape
        on = torch.rand(B, generator=gen) < c.prob
        a = _u(gen, B, c.scale)
        s = _u(gen, B, c.speed)
        k = _u(gen, B, c.time_stretch)
        sh = _u(gen, B, c.time_shift, 0.0) * 2.0  # fraction of the window -> normalised [-1, 1] units
        off = _u(gen, B * C, c.offset_m, 0.0).view(B, C)
        p = c.keep[0] + torch.rand(B, generator=gen) * (c.keep[1] - c.keep[0])
        # per channel: bin axis stretch f and shift o (half-window units), see warp()
        f = torch.ones(B, C)
        o = torch.zeros(B, C)
        for ci, name in enumerate(self.channels):
            kind, field = AXES[name]
            lo, hi = getattr(self.features, field)
            half = (hi - lo) / 2.0
            if kind == "vel":
                f[:, ci] = a * s
            elif kind != "level":  # the SNR of a point does not follow the gesture's geometry
                f[:, ci] = a
            if kind == "pos" and c.offset_m > 0:
                o[:, ci] = off[:, ci] / half
        f = torch.where(on[:, None], f, torch.ones_like(f))
        o = torch.where(on[:, None], o, torch.zeros_like(o))
        k = torch.where(on, k, torch.ones_like(k))
        sh = torch.where(on, sh, torch.zeros_like(sh))
        out = self.warp(x, f, o, k, sh)
        thin = on & (p < 1.0)
        if thin.any() and self.count_weights:
            out = out.clone() if out is x else out
            out[thin] = self.thin(out[thin], p[thin], None if density is None else density[thin.to(density.device)], gen)
        if out is x:
            return x
        return _renormalise(out, x, self.normalise)

    @staticmethod
    def warp(x: torch.Tensor, f: torch.Tensor, o: torch.Tensor, k: torch.Tensor, sh: torch.Tensor) -> torch.Tensor:
        """Bilinear resampling of ``x`` (B, C, H, T): the bin axis of channel c of instance b
        stretched by ``f[b, c]`` about the window centre and shifted by ``o[b, c]`` (in half-window
        units), the time axis stretched by ``k[b]`` about its centre and shifted by ``sh[b]``
        (half-window units); zeros come in from outside. Identity parameters return ``x``."""
        if not ((f != 1).any() or (o != 0).any() or (k != 1).any() or (sh != 0).any()):
            return x
        B, C, H, T = x.shape
        # align_corners=False: normalised coordinates of the pixel centres
        uh = (torch.arange(H, dtype=torch.float32) * 2 + 1) / H - 1
        ut = (torch.arange(T, dtype=torch.float32) * 2 + 1) / T - 1
        src_h = (uh.view(1, 1, H, 1) - o.view(B, C, 1, 1)) / f.view(B, C, 1, 1)   # (B, C, H, 1)
        src_t = (ut.view(1, 1, 1, T) - sh.view(B, 1, 1, 1)) / k.view(B, 1, 1, 1)  # (B, 1, 1, T)
        grid = torch.stack(torch.broadcast_tensors(src_t, src_h), dim=-1)         # (B, C, H, T, 2): (x=t, y=h)
        grid = grid.reshape(B * C, H, T, 2).to(x.device, x.dtype)
        return F.grid_sample(x.reshape(B * C, 1, H, T), grid, mode="bilinear", padding_mode="zeros",
                             align_corners=False).view(B, C, H, T)

    @staticmethod
    def thin(x: torch.Tensor, p: torch.Tensor, density: torch.Tensor | None, gen: torch.Generator) -> torch.Tensor:
        """Binomial point dropout of count histograms ``x`` (n, C, H, T) with keep probability
        ``p`` (n,), in the units of ``x`` (not renormalised). The counts are ``x`` scaled so a time
        column holds ``density`` points on average (10 where unknown)."""
        n = x.shape[0]
        col = x.sum(dim=2).mean(dim=2, keepdim=True).clamp_min(1e-12)  # (n, C, 1)
        if density is not None:
            d = density.to(x.device, x.dtype).view(-1, 1, 1)
            d = torch.where(torch.isfinite(d) & (d > 0), d, torch.full_like(d, 10.0))
        else:
            d = torch.full((n, 1, 1), 10.0, dtype=x.dtype, device=x.device)
        scale = (d / col).unsqueeze(-1)  # (n, C, 1, 1)
        counts = torch.round(x * scale).clamp_min(0)
        pk = p.to(x.dtype).view(-1, 1, 1, 1).expand_as(counts).cpu().contiguous()
        kept = torch.binomial(counts.cpu(), pk, generator=gen).to(x.device, x.dtype)
        return kept / scale


def _renormalise(out: torch.Tensor, ref: torch.Tensor, mode: str) -> torch.Tensor:
    """Each channel of ``out`` rescaled to the peak (or sum) of the same channel of ``ref``."""
    if mode == "sum":
        want, have = ref.sum(dim=(2, 3), keepdim=True), out.sum(dim=(2, 3), keepdim=True)
    else:
        want, have = ref.amax(dim=(2, 3), keepdim=True), out.amax(dim=(2, 3), keepdim=True)
    return torch.where(have > 0, out * (want / have.clamp_min(1e-12)), out)


def make_augmenter(augment: dict[str, Any] | AugmentConfig | None, features) -> Augmenter | None:
    """An :class:`Augmenter` for ``TrainConfig.augment`` (None or an inactive config: None)."""
    if augment is None:
        return None
    cfg = augment if isinstance(augment, AugmentConfig) else AugmentConfig.from_dict(dict(augment))
    return Augmenter(cfg, features) if cfg.active else None
