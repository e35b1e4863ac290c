"""IF (beat) signal of one FMCW MIMO frame for point scatterers (paper Section III-A, eqs. (1)-(2)).

Phase convention (obeyed exactly by :func:`synthesize_frame`): sample ``n`` of chirp ``c`` on
virtual element ``k`` of a scatterer is

    A * exp(j * (2*pi*f_b*n/fs + 4*pi*v_r*c*T_c/lambda + 2*pi*dot(p_k, u)/lambda))

with ``f_b = 2*S*R/c0`` the beat frequency, ``R`` the range, ``v_r = dot(v, u)`` the radial
velocity (positive = moving away), ``u`` the unit vector to the scatterer, ``T_c =
config.chirp_interval`` (the TDM loop), ``lambda = config.wavelength`` and ``p_k =
config.virtual_array[k]``. Positions are those at the start of the frame; motion enters only
through the Doppler phase (no range migration within a frame).

Only when ``config.tdm_motion_phase`` is set, element ``k`` (fired by TX ``m = k // num_rx``,
``m * chirp_period_s`` after TX 0 in each loop) gets the extra TDM-MIMO motion phase
``4*pi*v_r*m*chirp_period_s/lambda``; :func:`waveman.radar.dsp.detect` removes it again.

Amplitude: the radar equation ``P_r = Pt G^2 lambda^2 rcs / ((4 pi)^3 R^4)`` times the two-way
element power pattern ``cos(theta)^(2q)`` (``theta`` off boresight, ``q`` from
``config.element_beamwidth_deg``), zero beyond the IF anti-alias cut-off (``f_b`` above
``config.max_beat_frequency_hz``) and behind the array. Units: sqrt(W).

- Complex ADC: ``A = sqrt(P_r)`` (``|sample|^2 = P_r``), plus circular complex Gaussian noise of
  variance ``config.noise_power_w = k T0 fs NF``.
- Real-valued ADC (the default radar): the cube is still complex64, the ADC sample is its real
  part and the imaginary part is zero. The sample is ``Re(A exp(j phase))`` with
  ``A = sqrt(2 P_r)`` (a real sinusoid of mean power ``P_r``) plus real Gaussian noise of variance
  ``noise_power_w / 2`` (the thermal noise in the 0..fs/2 Nyquist band). Both choices give the same
  SNR after the range FFT, the matched-filter figure ``P_r N_s / noise_power_w``.
"""

from __future__ import annotations

import math

import numpy as np

from .config import SPEED_OF_LIGHT, RadarConfig
from .dsp import processing_gain

__all__ = ["synthesize_frame", "received_power_w", "element_pattern", "expected_snr_db", "scatterer_geometry"]


def _element_q(config: RadarConfig) -> float:
    """Exponent q of the element power pattern cos(theta)^q, half power at beamwidth / 2."""
    return math.log(0.5) / math.log(math.cos(math.radians(config.element_beamwidth_deg) / 2.0))


def element_pattern(config: RadarConfig, cos_off_boresight) -> np.ndarray:
    """One-way element power pattern ``cos(theta)^q`` (1 on boresight, 0 behind the array)."""
    c = np.clip(np.asarray(cos_off_boresight, dtype=np.float64), 0.0, 1.0)
    return c ** _element_q(config)


def _cos_off_boresight(azimuth_rad, elevation_rad) -> np.ndarray:
    # boresight is +y; u_y = cos(el) cos(az)
    return np.cos(elevation_rad) * np.cos(azimuth_rad)


def received_power_w(config: RadarConfig, range_m, rcs_m2, azimuth_rad=0.0, elevation_rad=0.0) -> np.ndarray:
    """Received power per ADC sample [W]: radar equation x two-way element pattern (broadcasts)."""
    r = np.asarray(range_m, dtype=np.float64)
    if np.any(~(r > 0)):
        raise ValueError("range_m: must be > 0")
    rcs = np.asarray(rcs_m2, dtype=np.float64)
    if np.any(~(rcs >= 0)):
        raise ValueError("rcs_m2: must be >= 0")
    pt = 10.0 ** ((config.tx_power_dbm - 30.0) / 10.0)
    g = 10.0 ** (config.antenna_gain_dbi / 10.0)
    lam = config.wavelength
    p = pt * g * g * lam * lam * rcs / ((4.0 * np.pi) ** 3 * r ** 4)
    f_b = 2.0 * config.slope_hz_per_s * r / SPEED_OF_LIGHT
    pattern = element_pattern(config, _cos_off_boresight(azimuth_rad, elevation_rad)) ** 2
    return np.where(f_b < config.max_beat_frequency_hz, p * pattern, 0.0)


def expected_snr_db(config: RadarConfig, range_m, rcs_m2, azimuth_rad=0.0, elevation_rad=0.0) -> np.ndarray:
    """SNR [dB] of a scatterer after range FFT x Doppler FFT x beamforming over the channels.

    ``P_r N_s N_c N_v / noise_power_w`` times the window losses of :mod:`waveman.radar.dsp`; it is
    what :func:`waveman.radar.dsp.detect` reports as ``snr`` (which corrects the scalloping loss of a
    target between bins). Not meaningful for near-static targets, which clutter removal cancels.
    """
    p = received_power_w(config, range_m, rcs_m2, azimuth_rad, elevation_rad)
    snr = p * processing_gain(config) / config.noise_power_w
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(snr)


def _check_scatterers(scatterers) -> np.ndarray:
    s = np.asarray(scatterers, dtype=np.float64)
    if s.ndim == 1 and s.size == 0:
        s = s.reshape(0, 7)
    if s.ndim != 2 or s.shape[1] != 7:
        raise ValueError(f"scatterers: expected shape (N, 7) = x, y, z, vx, vy, vz, rcs; got {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError("scatterers: contains NaN or inf")
    if np.any(s[:, 6] < 0):
        raise ValueError("scatterers: rcs (column 6) must be >= 0")
    if np.any(np.linalg.norm(s[:, :3], axis=1) <= 1e-6):
        raise ValueError("scatterers: a scatterer sits at the radar (range 0)")
    return s


def scatterer_geometry(scatterers) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(range_m (N,), unit vector u (N, 3), radial velocity v_r (N,), positive = moving away)."""
    s = _check_scatterers(scatterers)
    r = np.linalg.norm(s[:, :3], axis=1)
    u = s[:, :3] / r[:, None]
    return r, u, np.einsum("ij,ij->i", s[:, 3:6], u)


def synthesize_frame(config: RadarConfig, scatterers, rng=None, *, noise: bool = True) -> np.ndarray:
    """ADC cube of one frame, complex64 ``(num_chirps, num_virtual, num_samples)``.

    ``scatterers``: ``(N, 7)`` = x, y, z [m], vx, vy, vz [m/s], rcs [m^2] in the radar frame.
    ``rng``: a numpy Generator (or seed) for the thermal noise; ``noise=False`` gives the clean
    signal. The sum over scatterers of the separable phase factors (chirp x element x sample) is one
    matrix product, so cost grows as N x cube size multiply-adds, without any exp() on the cube.
    """
    s = _check_scatterers(scatterers)
    C, K, N = config.num_chirps, config.num_virtual, config.num_samples
    lam = config.wavelength
    real = not config.complex_adc
    if len(s):
        r, u, v_r = scatterer_geometry(s)
        az = np.arctan2(u[:, 0], u[:, 1])
        el = np.arcsin(np.clip(u[:, 2], -1.0, 1.0))
        amp = np.sqrt(received_power_w(config, r, s[:, 6], az, el) * (2.0 if real else 1.0))
        f_b = 2.0 * config.slope_hz_per_s * r / SPEED_OF_LIGHT
        n = np.arange(N)
        c = np.arange(C)
        ph_sample = 2 * np.pi * np.outer(f_b / config.sample_rate_hz, n)                 # (S, N)
        ph_chirp = 4 * np.pi * np.outer(v_r * config.chirp_interval / lam, c)           # (S, C)
        ph_elem = 2 * np.pi * (u @ config.virtual_array.T) / lam                        # (S, K)
        if config.tdm_motion_phase:
            slot_s = (np.arange(K) // config.num_rx) * config.chirp_period_s
            ph_elem = ph_elem + 4 * np.pi * np.outer(v_r / lam, slot_s)
        fast = (amp[:, None] * np.exp(1j * ph_sample)).astype(np.complex64)              # (S, N)
        slow = (np.exp(1j * ph_chirp)[:, :, None] * np.exp(1j * ph_elem)[:, None, :])    # (S, C, K)
        slow = slow.reshape(len(s), C * K).astype(np.complex64)
        if real:  # Re(slow^T fast) with two real products instead of one complex one
            sig = slow.real.T @ fast.real - slow.imag.T @ fast.imag
        else:
            sig = slow.T @ fast
        sig = sig.reshape(C, K, N)
    else:
        sig = np.zeros((C, K, N), np.float32 if real else np.complex64)
    if noise:
        rng = np.random.default_rng(rng)
        if real:
            sig = sig + rng.standard_normal((C, K, N), dtype=np.float32) * np.float32(math.sqrt(config.noise_power_w / 2))
        else:
            w = rng.standard_normal((C, K, N, 2), dtype=np.float32).view(np.complex64)[..., 0]
            sig = sig + w * np.float32(math.sqrt(config.noise_power_w / 2))
    if real:
        out = np.zeros((C, K, N), np.complex64)
        out.real = sig
        return out
    return np.ascontiguousarray(sig, dtype=np.complex64)
