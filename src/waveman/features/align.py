"""Spatially adaptive point-cloud alignment (paper Section IV-B).

One gesture instance (a sequence of PointCloud frames, the paper's aggregated point cloud j) is
mapped into a canonical frontal view: the gesture centre on boresight at the reference distance
``y0``. Steps of :func:`align`:

1. clean input: non-finite and static points (|v| < ``min_speed_mps``) are dropped (frames
   without points stay, empty);
2. density-based denoising (DBSCAN) of the instance's concatenated cloud; only the dominant
   cluster is kept (``AlignConfig.denoise = "before"``, default; ``"after"`` runs it after the
   reprojection as the paper orders it; both are the same for ``rigid``, which keeps distances);
3. :func:`estimate_offsets`: O_aP, elevation and azimuth offsets from the RT, ZT and XT
   spectrograms, eqs. (rt_centroid) and (angle_est);
4. reprojection: ``method="paper"`` eq. (align_with_proj) when y-bar > tau_y; ``"rigid"`` an
   exact rotation about the radar origin plus a translation along boresight; ``"none"`` nothing;
5. centre normalisation: the instance (its dominant cluster, once denoised) is translated so its centroid is at
   ``(0, y0, 0)``. One shift for the whole instance, never per frame, so motion across frames
   (a swipe's lateral travel) survives.

Denoising before estimation is a deliberate change of order: clutter (static reflectors near
the radar, multipath) biases the thresholded centroids of eq. (rt_centroid), and DBSCAN in the
radar's metric coordinates needs no knowledge of the offsets.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, Sequence

import numpy as np

from ..configio import ConfigError, from_dict, to_dict
from ..radar.pointcloud import PointCloud
from . import table
from .denoise import dominant_cluster
from .table import AZ, EL, A, R, X, Y, Z, V

METHODS = ("paper", "rigid", "none")
USER_ESTIMATORS = ("front", "fastest", "rt_centroid")


@dataclass(frozen=True)
class AlignConfig:
    """Parameters of the alignment (saved with every model).

    - ``range_resolution_m``, ``num_range_bins``: r_res and N_adc/2 of eq. (rt_centroid); the RT
      spectrogram of the estimator has bins i = 0..num_range_bins-1 centred on i * r_res.
    - ``xz_resolution_m``, ``x_extent_m``, ``z_extent_m``: bins of the XT/ZT spectrograms the
      horizontal/vertical displacements come from (+-extent).
    - ``amplitude_threshold``: A_thre-r, as a fraction of the strongest cell of each spectrogram
      (so it does not depend on the radar's absolute amplitude calibration).
    - ``tau_y_m``: the reprojection of ``paper`` runs when y-bar > tau_y.
    - ``reference_distance_m``: y0, the canonical distance every gesture is mapped to.
    - ``dbscan_eps_m``, ``dbscan_min_samples``, ``dbscan_backend``: the denoising.
    - ``min_points``: an instance with fewer points left after cleaning is unusable.
    - ``min_speed_mps``: points with |radial velocity| below it are static (walls, furniture, the
      still body) and are dropped by every method, ``none`` included: static-clutter removal is
      sensor cleaning, not alignment (0 keeps everything).
    - ``user_estimator``: how ``Aligned.user`` is estimated, the paper's representative
      scattering point, the gesturing hand. ``"front"`` (default): range = the
      ``user_range_quantile`` of the moving cloud's ranges, direction = the fastest scatterers'
      (:func:`front_point`); ``"fastest"``: the fastest scatterer of every frame
      (:func:`fastest_point`); ``"rt_centroid"``: the offsets of eq. (rt_centroid)/(angle_est),
      which the reprojection uses in every case. ``USER_FIELDS`` change no feature.
    """

    range_resolution_m: float = 0.05
    num_range_bins: int = 128
    xz_resolution_m: float = 0.05
    x_extent_m: float = 4.0
    z_extent_m: float = 3.0
    amplitude_threshold: float = 0.0
    tau_y_m: float = 0.3
    reference_distance_m: float = 1.5
    dbscan_eps_m: float = 0.25
    dbscan_min_samples: int = 5
    dbscan_backend: Literal["grid", "sklearn"] = "grid"
    denoise: Literal["before", "after", "off"] = "before"
    min_points: int = 10
    min_speed_mps: float = 0.1
    user_estimator: Literal["front", "fastest", "rt_centroid"] = "front"
    user_range_quantile: float = 0.15

    #: fields that only change ``Aligned.user``, never the aligned points
    USER_FIELDS: ClassVar[tuple[str, ...]] = ("user_estimator", "user_range_quantile")

    def __post_init__(self) -> None:
        for k in ("range_resolution_m", "xz_resolution_m", "x_extent_m", "z_extent_m",
                  "reference_distance_m", "dbscan_eps_m"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"align.{k}: must be a positive finite number, got {v!r}")
        if not (0.0 <= self.amplitude_threshold < 1.0):
            raise ConfigError(f"align.amplitude_threshold: must be in [0, 1), got {self.amplitude_threshold!r}")
        if not (math.isfinite(self.min_speed_mps) and self.min_speed_mps >= 0):
            raise ConfigError(f"align.min_speed_mps: must be >= 0, got {self.min_speed_mps!r}")
        if not (math.isfinite(self.tau_y_m) and self.tau_y_m >= 0):
            raise ConfigError(f"align.tau_y_m: must be >= 0, got {self.tau_y_m!r}")
        for k in ("num_range_bins", "dbscan_min_samples", "min_points"):
            v = getattr(self, k)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"align.{k}: must be a positive integer, got {v!r}")
        if self.dbscan_backend not in ("grid", "sklearn"):
            raise ConfigError(f"align.dbscan_backend: {self.dbscan_backend!r} is not one of grid, sklearn")
        if self.denoise not in ("before", "after", "off"):
            raise ConfigError(f"align.denoise: {self.denoise!r} is not one of before, after, off")
        if not (isinstance(self.user_range_quantile, (int, float)) and 0.0 <= self.user_range_quantile <= 1.0):
            raise ConfigError(f"align.user_range_quantile: must be in [0, 1], got {self.user_range_quantile!r}")
        if self.user_estimator not in USER_ESTIMATORS:
            raise ConfigError(f"align.user_estimator: {self.user_estimator!r} is not one of "
                              f"{', '.join(USER_ESTIMATORS)}")

    def replace(self, **changes: Any) -> "AlignConfig":
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: dict[str, Any], section: str = "align") -> "AlignConfig":
        return from_dict(cls, data, section)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


@dataclass(frozen=True)
class UserPosition:
    """Estimated gesture (hand) centre in the radar frame; angles in degrees (an edge type:
    it goes to the robot and into files)."""

    range_m: float
    azimuth_deg: float
    elevation_deg: float
    x: float
    y: float
    z: float

    @classmethod
    def from_spherical(cls, range_m: float, azimuth_rad: float, elevation_rad: float) -> "UserPosition":
        ce = math.cos(elevation_rad)
        return cls(float(range_m), math.degrees(azimuth_rad), math.degrees(elevation_rad),
                   range_m * ce * math.sin(azimuth_rad), range_m * ce * math.cos(azimuth_rad),
                   range_m * math.sin(elevation_rad))

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


class Aligned:
    """Result of :func:`align`. ``usable`` is False (with ``reason``) when the instance cannot be
    aligned; ``frames`` then holds the cleaned, unaligned frames and ``user`` may be None.

    ``points`` (P, 9) / ``offsets`` (F+1,) are the aligned instance as a flat table
    (:mod:`waveman.features.table`); ``frames`` is built from them on first use.
    ``centre`` is the eq. (rt_centroid)/(angle_est) estimate the reprojection used (equal to
    ``user`` when ``AlignConfig.user_estimator == "rt_centroid"``).
    """

    def __init__(self, points: np.ndarray, offsets: np.ndarray, like: Sequence[PointCloud],
                 user: UserPosition | None, usable: bool = True, reason: str = "", method: str = "paper",
                 y_bar_m: float = float("nan"), projected: bool = False,
                 centre: UserPosition | None = None) -> None:
        self.points, self.offsets, self._like = points, offsets, like
        self.user, self.usable, self.reason, self.method = user, usable, reason, method
        self.y_bar_m, self.projected = y_bar_m, projected
        self.centre = centre
        self._frames: list[PointCloud] | None = None

    @property
    def frames(self) -> list[PointCloud]:
        if self._frames is None:
            self._frames = table.unstack(self.points, self.offsets, self._like)
        return self._frames

    def __repr__(self) -> str:
        return (f"Aligned(method={self.method!r}, usable={self.usable}, reason={self.reason!r}, "
                f"points={len(self.points)}, frames={len(self.offsets) - 1}, user={self.user})")


def _set_cartesian(pts: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> None:
    """Write x, y, z and the derived range/azimuth/elevation (DESIGN conventions)."""
    r = np.sqrt(x * x + y * y + z * z)
    pts[:, X], pts[:, Y], pts[:, Z], pts[:, R] = x, y, z, r
    pts[:, AZ] = np.arctan2(x, y)
    pts[:, EL] = np.arcsin(np.clip(np.divide(z, r, out=np.zeros_like(z), where=r > 0), -1.0, 1.0))


# -- eqs. (rt_centroid), (angle_est) ------------------------------------------------------------

def _thresholded_centroid(values: np.ndarray, frame_of: np.ndarray, weights: np.ndarray, num_frames: int,
                          resolution: float, low: float, num_bins: int, threshold: float) -> float:
    """Eq. (rt_centroid) on one spectrogram: the mean bin value over the time-bin cells whose
    amplitude exceeds ``threshold`` x the strongest cell. Bin i is centred on low + i * res."""
    b = np.rint((values - low) / resolution).astype(np.int64)
    ok = (b >= 0) & (b < num_bins)
    if not ok.any():
        return float("nan")
    cells = np.bincount(frame_of[ok] * num_bins + b[ok], weights=weights[ok], minlength=num_frames * num_bins)
    above = np.flatnonzero(cells > threshold * cells.max())
    if above.size == 0:  # all cells equal (threshold 0 and a single value): take the occupied ones
        above = np.flatnonzero(cells > 0)
    return float(low + resolution * (above % num_bins).mean())


def _estimate(pts: np.ndarray, offsets: np.ndarray, config: AlignConfig) -> tuple[float, float, float, float, float]:
    """(O_aP, O_aP_h, O_aP_v, azimuth_rad, elevation_rad) of a cleaned, non-empty instance."""
    nf = len(offsets) - 1
    frame_of = table.frame_of(offsets)
    w = np.maximum(pts[:, A], 0.0)
    if not (w > 0).any():
        w = np.ones(len(pts))
    c = config
    o_ap = _thresholded_centroid(pts[:, R], frame_of, w, nf, c.range_resolution_m, 0.0, c.num_range_bins,
                                 c.amplitude_threshold)
    nx = int(round(2 * c.x_extent_m / c.xz_resolution_m)) + 1
    nz = int(round(2 * c.z_extent_m / c.xz_resolution_m)) + 1
    h = _thresholded_centroid(pts[:, X], frame_of, w, nf, c.xz_resolution_m, -c.x_extent_m, nx, c.amplitude_threshold)
    v = _thresholded_centroid(pts[:, Z], frame_of, w, nf, c.xz_resolution_m, -c.z_extent_m, nz, c.amplitude_threshold)
    if not (math.isfinite(o_ap) and math.isfinite(h) and math.isfinite(v)) or o_ap <= 0:
        return float("nan"), h, v, float("nan"), float("nan")
    # Eq. (angle_est). Clip: h and v come from other cells than O_aP and can exceed it slightly.
    elevation = math.asin(max(-1.0, min(1.0, v / o_ap)))
    # The paper's arcsin(O_aP_h / O_aP) is the cone angle from the vertical plane; WaveMan's
    # azimuth is atan2(x, y) (DESIGN.md), so convert: equal at zero elevation.
    sin_cone = max(-1.0, min(1.0, h / o_ap))
    horiz = math.sqrt(max(0.0, 1.0 - sin_cone ** 2 - math.sin(elevation) ** 2))
    azimuth = math.atan2(sin_cone, horiz) if horiz > 0 else math.copysign(math.pi / 2, sin_cone)
    return o_ap, h, v, azimuth, elevation


def fastest_point(pts: np.ndarray, offsets: np.ndarray) -> UserPosition | None:
    """The paper's representative scattering point: the gesturing hand, found as the fastest
    scatterer (largest |radial velocity|) of every frame; frames without points are skipped.

    The hand ends the arm's kinematic chain, so it moves fastest; the centroid of the whole
    moving cloud (eq. (rt_centroid)) also holds the forearm and upper arm, behind the hand.
    Points tied at a frame's top speed (quantised Doppler: mHomeGes steps of 0.356 m/s) share
    that frame's vote, so the points' storage order (by range in the TI demo) cannot bias it.
    Range = mean range of the selected points (each frame weighs the same); angles from their
    Cartesian centroid. None for an empty table.
    """
    if len(pts) == 0:
        return None
    s = np.abs(pts[:, V])
    fo = table.frame_of(offsets)
    top = np.full(len(offsets) - 1, -np.inf)
    np.maximum.at(top, fo, s)
    tie = s >= top[fo] * (1 - 1e-6)
    w = 1.0 / np.bincount(fo[tie], minlength=len(offsets) - 1)[fo[tie]]
    w /= w.sum()
    c = w @ pts[tie][:, [X, Y, Z]]
    norm = math.sqrt(float(c @ c))
    if norm == 0:
        return None
    return UserPosition.from_spherical(float(w @ pts[tie, R]), math.atan2(c[0], c[1]),
                                       math.asin(max(-1.0, min(1.0, c[2] / norm))))


def front_point(pts: np.ndarray, offsets: np.ndarray, quantile: float = 0.15) -> UserPosition | None:
    """The gesturing hand as the *front* of the moving cloud: its range is the ``quantile`` of the
    moving points' ranges, its direction that of the fastest scatterers (:func:`fastest_point`).

    A person gesturing towards the radar holds the hand in front of the forearm and the body, so
    the hand is the moving scatterer nearest to the radar. At long range the hand's small RCS
    falls below the CFAR threshold in many frames and the fastest point of such a frame is the
    forearm, 10-15 cm behind it; the near edge of the whole instance's range distribution still
    holds the frames where the hand was seen. A low quantile rather than the minimum keeps a
    single noisy range from deciding. The direction is the fastest scatterers': angles are
    measured by the array, not the range, and the fastest points are the hand's or next to it.
    None for an empty table.
    """
    fast = fastest_point(pts, offsets)
    if fast is None:
        return None
    r = float(np.quantile(pts[:, R], quantile))
    return UserPosition.from_spherical(r, math.radians(fast.azimuth_deg), math.radians(fast.elevation_deg))


def _user(pts: np.ndarray, offsets: np.ndarray, centre: UserPosition | None,
          config: AlignConfig) -> UserPosition | None:
    if config.user_estimator == "front":
        return front_point(pts, offsets, config.user_range_quantile)
    return fastest_point(pts, offsets) if config.user_estimator == "fastest" else centre


def _clean(frames: Sequence[PointCloud], min_speed_mps: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    pts, offsets = table.stack(frames, "align")
    keep = np.isfinite(pts[:, [X, Y, Z, V, A]]).all(axis=1)
    if min_speed_mps > 0:
        keep &= np.abs(pts[:, V]) >= min_speed_mps
    if not keep.all():
        pts, offsets = table.keep(pts, offsets, keep)
    # Derived spherical fields are recomputed from x, y, z so every source obeys one convention.
    if len(pts):
        _set_cartesian(pts, pts[:, X].copy(), pts[:, Y].copy(), pts[:, Z].copy())
    return pts, offsets


def estimate_offsets(frames: Sequence[PointCloud], config: AlignConfig = AlignConfig()) -> tuple[float, float, float]:
    """(range_m, azimuth_rad, elevation_rad) of the gesture: O_aP of eq. (rt_centroid) and the
    offsets of eq. (angle_est) from the RT, XT and ZT spectrogram centroids.

    Non-finite and static points (|v| < ``config.min_speed_mps``) are ignored. Raises ValueError
    for an empty sequence or one without such a point.
    """
    pts, offsets = _clean(frames, config.min_speed_mps)
    if len(pts) == 0:
        raise ValueError("estimate_offsets: the instance has no finite moving points")
    o_ap, _, _, az, el = _estimate(pts, offsets, config)
    return o_ap, az, el


# -- eq. (align_with_proj) and the rigid alternative -----------------------------------------------

def reproject_paper(pts: np.ndarray, range_m: float, azimuth: float, elevation: float, config: AlignConfig) -> None:
    """Eq. (align_with_proj), in place, with phi = elevation and theta = azimuth offsets:

        r_b = r_a cos(phi) cos(theta)
        phi_b = arctan(k tan(phi_a - phi)),  theta_b = arctan(k tan(theta_a - theta))
        A_b = A_a / (cos(phi) cos(theta))

    Interpretation choices:
    - the paper writes ``theta_a + theta``; its azimuth offset is measured with the opposite
      sense to WaveMan's (x right, azimuth = atan2(x, y)), since with our sign ``+`` would double
      the offset instead of compensating it (Fig. 3: offsets are compensated). We subtract both.
    - the factor written ``y0`` inside ``arctan(y0 tan(.))`` must be dimensionless; we read it
      as k = O_aP / y0 (gesture range over reference distance), the ratio that makes a lateral
      extent L seen from range O_aP subtend the angle it would subtend from y0
      (tan(theta_b) = L / y0), so lateral and vertical sizes survive. (k = y-bar / y0 shrinks them
      by cos(phi) cos(theta), 19 % at 35 deg; k = 1, the literal y0 = 1 m, is a pure rotation.)
      The r_b line, as written, still compresses extents along the range by cos(phi) cos(theta).
    - the distance normalisation the equation leaves to y0 is done on the range: r_b is shifted
      so the instance's mean r_b equals y0 before returning to Cartesian coordinates.
    """
    cp, ct = math.cos(elevation), math.cos(azimuth)
    k = range_m / config.reference_distance_m
    r_b = pts[:, R] * (cp * ct)
    # arctan(k tan(.)) stays on the principal branch: offsets are within +-90 deg.
    el_b = np.arctan(k * np.tan(np.clip(pts[:, EL] - elevation, -1.5, 1.5)))
    az_b = np.arctan(k * np.tan(np.clip(pts[:, AZ] - azimuth, -1.5, 1.5)))
    r_b += config.reference_distance_m - r_b.mean()
    pts[:, A] /= cp * ct
    ce = np.cos(el_b)
    _set_cartesian(pts, r_b * ce * np.sin(az_b), r_b * ce * np.cos(az_b), r_b * np.sin(el_b))


def rotation_to_boresight(azimuth: float, elevation: float) -> np.ndarray:
    """3x3 rotation about the radar origin taking direction (azimuth, elevation) onto +y:
    first about z by the azimuth, then about x by the elevation. Rotations keep the sign of
    lateral motion, so left and right stay distinct."""
    ca, sa, ce, se = math.cos(azimuth), math.sin(azimuth), math.cos(elevation), math.sin(elevation)
    rz = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ce, se], [0.0, -se, ce]])
    return rx @ rz


def reproject_rigid(pts: np.ndarray, range_m: float, azimuth: float, elevation: float, config: AlignConfig) -> None:
    """In place: rotate so the gesture centre lies on boresight, translate it to y0, and scale
    amplitude by (R_a / R_b)^2 (radar equation: received power ~ R^-4, amplitude ~ R^-2).
    Radial velocities are kept: the rotation keeps every radial direction and the translation
    changes them by less than the gesture's angular size."""
    rot = rotation_to_boresight(azimuth, elevation)
    xyz = pts[:, [X, Y, Z]] @ rot.T
    xyz[:, 1] += config.reference_distance_m - range_m
    r_a = pts[:, R].copy()
    _set_cartesian(pts, xyz[:, 0], xyz[:, 1], xyz[:, 2])
    pts[:, A] *= np.divide(r_a, pts[:, R], out=np.ones_like(r_a), where=pts[:, R] > 0) ** 2


def _centre(pts: np.ndarray, config: AlignConfig) -> None:
    """Centre normalisation: translate the instance so its centroid is at (0, y0, 0)."""
    c = pts[:, [X, Y, Z]].mean(axis=0)
    _set_cartesian(pts, pts[:, X] - c[0], pts[:, Y] - c[1] + config.reference_distance_m, pts[:, Z] - c[2])


def _denoise(pts: np.ndarray, offsets: np.ndarray, config: AlignConfig) -> tuple[np.ndarray, np.ndarray, bool]:
    mask = dominant_cluster(pts[:, [X, Y, Z]], config.dbscan_eps_m, config.dbscan_min_samples,
                            config.dbscan_backend, weights=np.maximum(pts[:, A], 0.0))
    if not mask.any():
        return pts, offsets, False
    p, o = table.keep(pts, offsets, mask)
    return p, o, True


def align(frames: Sequence[PointCloud], config: AlignConfig = AlignConfig(), method: str = "paper") -> Aligned:
    """Align one gesture instance into the canonical frontal view (module docstring).

    Bad input: an empty sequence or a non-PointCloud raises ValueError; non-finite and static
    points are dropped; an instance with fewer than ``min_points`` finite moving points, where
    DBSCAN finds no cluster, or outside the estimator's windows returns ``usable=False`` with the
    reason (``frames`` then cleaned but not aligned).
    """
    if method not in METHODS:
        raise ValueError(f"align: method {method!r} is not one of {', '.join(METHODS)}")
    pts, offsets = _clean(frames, config.min_speed_mps)
    frames = list(frames)
    if len(pts) < config.min_points:
        return Aligned(pts, offsets, frames, None, False,
                       f"{len(pts)} finite moving points, need at least {config.min_points}", method)
    if method == "none":
        o_ap, _, _, az, el = _estimate(pts, offsets, config)
        centre = UserPosition.from_spherical(o_ap, az, el) if math.isfinite(o_ap) else None
        return Aligned(pts, offsets, frames, _user(pts, offsets, centre, config), True, "", method,
                       float(pts[:, Y].mean()), centre=centre)
    if config.denoise == "before":
        pts, offsets, found = _denoise(pts, offsets, config)
        if not found:
            return Aligned(pts, offsets, frames, None, False, "DBSCAN found no cluster", method)
    o_ap, _, _, az, el = _estimate(pts, offsets, config)
    if not math.isfinite(o_ap):
        return Aligned(pts, offsets, frames, None, False,
                       "no spectrogram cell inside the estimator's range/x/z windows", method)
    centre = UserPosition.from_spherical(o_ap, az, el)
    user = _user(pts, offsets, centre, config)  # before the reprojection moves the points
    y_bar = float((pts[:, R] * np.cos(pts[:, EL]) * np.cos(pts[:, AZ])).mean())  # eq. (y-bar)
    projected = False
    if method == "paper":
        if y_bar > config.tau_y_m:
            reproject_paper(pts, o_ap, az, el, config)
            projected = True
    else:
        reproject_rigid(pts, o_ap, az, el, config)
        projected = True
    if config.denoise == "after":
        pts, offsets, found = _denoise(pts, offsets, config)
        if not found:
            return Aligned(pts, offsets, frames, user, False, "DBSCAN found no cluster", method, y_bar,
                           projected, centre)
    _centre(pts, config)
    return Aligned(pts, offsets, frames, user, True, "", method, y_bar, projected, centre)
