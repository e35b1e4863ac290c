"""The live range-Doppler map: points land in their (range, velocity) cell, the map decays with
its half-life, and the page's encoding is the counts on a log scale."""

import base64
import math

import numpy as np
import pytest

from waveman.configio import ConfigError
from waveman.dashboard.rangedoppler import RangeDopplerConfig, RangeDopplerMap
from waveman.radar.config import RadarConfig
from waveman.radar.pointcloud import PointCloud

CFG = RangeDopplerConfig(max_range_m=6.4, max_velocity_mps=6.4, range_bins=64, velocity_bins=64, half_life_s=0.5)


def cloud(range_m, velocity_mps, t=0.0):
    """Points on boresight (x = z = 0, so range = y) at the given ranges and radial velocities."""
    r = np.asarray(range_m, dtype=float)
    return PointCloud.from_xyz(np.zeros_like(r), r, np.zeros_like(r), np.asarray(velocity_mps, dtype=float),
                               np.ones_like(r), timestamp=t)


def test_points_land_in_the_cell_of_their_range_and_velocity():
    rd = RangeDopplerMap(CFG)
    # cell width 0.1 m x 0.2 m/s: 2.05 m -> range bin 20; -1.1 m/s -> velocity bin (6.4 - 1.1) / 0.2 = 26
    rd.push(cloud([2.05, 2.05, 2.05, 4.55, 0.05], [-1.1, -1.1, -1.1, 0.5, 6.3]))
    expected = {(20, 26): 3, (45, 34): 1, (0, 63): 1}
    got = {tuple(int(i) for i in ij): rd.counts[tuple(ij)] for ij in np.argwhere(rd.counts > 0)}
    assert got == expected
    assert rd.outside == 0


def test_points_outside_the_axes_and_non_finite_points_are_not_drawn():
    rd = RangeDopplerMap(CFG)
    rd.push(cloud([7.0, 2.0, np.nan, 2.0], [0.0, -7.0, 0.0, 0.1]))
    assert rd.counts.sum() == 1.0
    assert rd.outside == 3


def test_a_steady_reflector_settles_at_one_over_one_minus_the_decay_and_halves_in_a_half_life():
    period_s = 0.05
    rd = RangeDopplerMap(CFG)
    for i in range(400):  # 20 s at 20 frames/s: decay^400 = 0.5^40, converged
        rd.push(cloud([3.05], [0.1], t=i * period_s))
    decay = 0.5 ** (period_s / CFG.half_life_s)
    assert rd.counts[30, 32] == pytest.approx(1.0 / (1.0 - decay), rel=1e-9)  # 14.93 counts
    before = rd.counts[30, 32]
    for i in range(400, 410):  # the reflector vanishes: 10 empty frames = 0.5 s = one half-life
        rd.push(cloud([], [], t=i * period_s))
    assert rd.counts[30, 32] == pytest.approx(before / 2, rel=1e-9)


def test_dropped_frames_decay_by_the_time_between_timestamps_and_a_restart_does_not_decay():
    rd = RangeDopplerMap(CFG)
    rd.push(cloud([1.05], [0.1], t=10.0))
    rd.push(cloud([], [], t=11.0))  # 1 s later (frames lost between): two half-lives
    assert rd.counts[10, 32] == pytest.approx(0.25)
    rd.push(cloud([1.05], [0.1], t=0.0))  # the source restarted: no decay, the point is added
    assert rd.counts[10, 32] == pytest.approx(1.25)


def test_half_life_zero_shows_the_current_frame_only():
    rd = RangeDopplerMap(RangeDopplerConfig(6.4, 6.4, half_life_s=0.0))
    rd.push(cloud([1.05, 1.05], [0.1, 0.1], t=0.0))
    rd.push(cloud([2.05], [0.1], t=0.05))
    assert rd.counts.sum() == 1.0 and rd.counts[20, 32] == 1.0


def test_the_message_is_the_counts_on_a_log_scale_with_the_peak_at_255():
    rd = RangeDopplerMap(CFG)
    rd.push(cloud([2.05] * 9 + [4.05], [0.1] * 9 + [0.1]))
    msg = rd.message()
    cells = np.frombuffer(base64.b64decode(msg["b64"]), dtype=np.uint8).reshape(64, 64)
    assert msg["peak"] == 9.0
    assert cells[20, 32] == 255
    assert cells[40, 32] == round(255 * math.log(2) / math.log(10))  # 1 count of a peak of 9: 77
    assert np.count_nonzero(cells) == 2
    empty = RangeDopplerMap(CFG).message()
    assert empty["peak"] == 0.0 and not any(base64.b64decode(empty["b64"]))


def test_default_axes_are_the_radars_unambiguous_range_and_velocity():
    radar = RadarConfig.preset("mercury60")
    cfg = RangeDopplerConfig.for_radar(radar)
    assert cfg.max_range_m == pytest.approx(6.34, abs=0.01) and cfg.max_velocity_mps == pytest.approx(6.40, abs=0.01)
    assert RangeDopplerConfig.for_radar(radar, half_life_s=2.0).half_life_s == 2.0


@pytest.mark.parametrize("kwargs, field", [
    ({"max_range_m": 0.0}, "range_doppler.max_range_m"),
    ({"max_velocity_mps": float("nan")}, "range_doppler.max_velocity_mps"),
    ({"range_bins": 1}, "range_doppler.range_bins"),
    ({"velocity_bins": 64.0}, "range_doppler.velocity_bins"),
    ({"half_life_s": -0.1}, "range_doppler.half_life_s"),
])
def test_bad_config_names_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        RangeDopplerConfig(**{"max_range_m": 6.0, "max_velocity_mps": 6.0, **kwargs})
