import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from .synth import canonical_instance, place
from waveman.configio import ConfigError
from waveman.features.align import AlignConfig, UserPosition, align, estimate_offsets, rotation_to_boresight
from waveman.features.spectrogram import FeatureConfig, spectrograms
from waveman.radar.pointcloud import PointCloud, concatenate

CANON = canonical_instance("push", points_per_frame=25)


def _centroid(frames):
    return concatenate(frames).xyz.astype(float).mean(axis=0)


@pytest.mark.parametrize("distance_m,az_deg,el_deg", [(1.5, 0, 0), (3.0, 30, -10), (4.5, -45, 15), (2.2, 60, 5)])
def test_estimator_recovers_known_offsets(distance_m, az_deg, el_deg):
    frames = place(CANON, distance_m, math.radians(az_deg), math.radians(el_deg))
    r, az, el = estimate_offsets(frames)
    # truth: the centroid of the placed cloud (the canonical centre is on the gesture's track)
    c = _centroid(frames)
    assert abs(r - np.linalg.norm(c)) < 0.05
    assert abs(math.degrees(az) - az_deg) < 2.0
    assert abs(math.degrees(el) - el_deg) < 2.0


@settings(max_examples=25, deadline=None)
@given(distance_m=st.floats(1.0, 5.0), az_deg=st.floats(-55, 55), el_deg=st.floats(-25, 25))
def test_estimator_and_rigid_alignment_property(distance_m, az_deg, el_deg):
    frames = place(CANON, distance_m, math.radians(az_deg), math.radians(el_deg))
    r, az, el = estimate_offsets(frames)
    assert abs(r - distance_m) < 0.05
    assert abs(math.degrees(az) - az_deg) < 2.0 and abs(math.degrees(el) - el_deg) < 2.0
    cfg = AlignConfig(denoise="off")
    out = align(frames, cfg, method="rigid")
    assert out.usable and out.projected
    got = concatenate(out.frames).xyz.astype(float)
    want = np.concatenate([c[:, :3] for c in CANON])
    want = want - want.mean(axis=0) + [0.0, cfg.reference_distance_m, 0.0]
    assert np.abs(got - want).max() < 0.02  # every point back within 2 cm


def test_rigid_amplitude_follows_radar_equation():
    cfg = AlignConfig(denoise="off", reference_distance_m=1.5)
    near = align(place(CANON, 1.5, 0.0, 0.0), cfg, method="rigid")
    far = align(place(CANON, 4.0, math.radians(40), math.radians(-10)), cfg, method="rigid")
    a_near = concatenate(near.frames).amplitude
    a_far = concatenate(far.frames).amplitude
    raw_far = concatenate(place(CANON, 4.0, math.radians(40), math.radians(-10))).amplitude
    assert np.median(a_far / raw_far) > 5.0  # (4 / 1.5)^2 = 7.1 before correction
    assert np.allclose(a_far, a_near, rtol=0.03)


def test_rotation_is_proper_and_maps_direction_to_boresight():
    for az, el in [(0.3, -0.2), (-1.0, 0.4)]:
        rot = rotation_to_boresight(az, el)
        assert np.allclose(rot @ rot.T, np.eye(3)) and np.isclose(np.linalg.det(rot), 1.0)
        d = np.array([math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)])
        assert np.allclose(rot @ d, [0, 1, 0])


def _x_slope(frames):
    xs = [f.x.mean() for f in frames if len(f)]
    return np.polyfit(np.arange(len(xs)), xs, 1)[0]


@pytest.mark.parametrize("method", ["paper", "rigid"])
@pytest.mark.parametrize("az_deg", [-35.0, 35.0])
def test_left_and_right_stay_distinct(method, az_deg):
    for gesture, sign in (("swipe_left", -1), ("swipe_right", 1)):
        frames = place(canonical_instance(gesture), 3.0, math.radians(az_deg), math.radians(8))
        out = align(frames, method=method)
        assert out.usable
        slope = _x_slope(out.frames)
        assert np.sign(slope) == sign, (gesture, slope)
        # and the lateral travel keeps its metric size (0.5 m over the gesture), within 15 %
        travel = slope * (len(out.frames) - 1)
        assert abs(abs(travel) - 0.5) < 0.075, travel


def _corr(a, b):
    a, b = a.ravel() - a.mean(), b.ravel() - b.mean()
    return float(a @ b / math.sqrt((a @ a) * (b @ b)))


@pytest.mark.parametrize("method", ["paper", "rigid"])
def test_alignment_makes_positions_look_alike(method):
    cfg = FeatureConfig(channels=("RT", "XT", "ZT"))
    raw_cfg = FeatureConfig.preset("raw").replace(channels=("RT", "XT", "ZT"))
    canon = canonical_instance("wave")
    ref = place(canon, 1.5, 0.0, 0.0)
    other = place(canon, 3.5, math.radians(35), math.radians(-12))
    raw = _corr(spectrograms(ref, raw_cfg), spectrograms(other, raw_cfg))
    aligned = _corr(spectrograms(align(ref, method=method), cfg), spectrograms(align(other, method=method), cfg))
    assert aligned > 0.85 and aligned > raw + 0.3, (raw, aligned)


def test_paper_method_is_near_identity_at_the_reference_view():
    cfg = AlignConfig(denoise="off", reference_distance_m=1.5, tau_y_m=0.3)
    frames = place(CANON, 1.5, 0.0, 0.0)
    out = align(frames, cfg, method="paper")
    assert out.projected and abs(out.y_bar_m - 1.5) < 0.05
    got = concatenate(out.frames).xyz.astype(float)
    want = concatenate(frames).xyz.astype(float)
    want = want - want.mean(0) + [0, 1.5, 0]
    assert np.abs(got - want).max() < 0.02


def test_tau_y_switches_projection_off():
    frames = place(CANON, 1.0, math.radians(20), 0.0)
    out = align(frames, AlignConfig(tau_y_m=2.0), method="paper")
    assert out.usable and not out.projected and out.y_bar_m < 2.0
    assert align(frames, AlignConfig(tau_y_m=0.5), method="paper").projected


def test_denoising_drops_clutter_and_user_position():
    frames = place(CANON, 3.0, math.radians(-25), math.radians(5), noise=4, rng=np.random.default_rng(5))
    # CANON is a blob without a hand ahead of an arm, all points equally fast: its centre is what
    # the fastest-scatterer estimate finds (the default "front" takes the blob's near edge)
    out = align(frames, AlignConfig(user_estimator="fastest"), method="rigid")
    assert out.usable
    n_in = sum(len(f) for f in frames)
    n_out = sum(len(f) for f in out.frames)
    assert n_in - n_out >= 0.7 * 4 * len(frames)  # most clutter points removed
    assert n_out >= 0.95 * 25 * len(frames)        # the gesture kept
    u = out.user
    assert abs(u.range_m - 3.0) < 0.05 and abs(u.azimuth_deg + 25) < 2 and abs(u.elevation_deg - 5) < 2
    assert math.isclose(u.x, u.range_m * math.cos(math.radians(u.elevation_deg)) * math.sin(math.radians(u.azimuth_deg)))
    assert set(u.to_dict()) == {"range_m", "azimuth_deg", "elevation_deg", "x", "y", "z"}
    none = align(frames, method="none")  # no DBSCAN: only static points go
    moving = sum(int((abs(f.velocity) >= AlignConfig().min_speed_mps).sum()) for f in frames)
    assert sum(len(f) for f in none.frames) == moving < n_in and none.user is not None


def test_bad_input_outcomes():
    with pytest.raises(ValueError, match="empty"):
        align([])
    with pytest.raises(ValueError, match="one PointCloud"):
        align(PointCloud.empty())
    with pytest.raises(ValueError, match="method"):
        align(place(CANON, 2, 0, 0), method="magic")
    with pytest.raises(ValueError, match="not a PointCloud"):
        align([np.zeros((3, 9))])
    empty = align([PointCloud.empty(frame_index=i) for i in range(5)])
    assert not empty.usable and "finite moving points" in empty.reason and len(empty.frames) == 5
    with pytest.raises(ValueError, match="no finite moving points"):
        estimate_offsets([PointCloud.empty()])
    # static points only (|v| below min_speed_mps): nothing moving -> unusable
    still = [PointCloud.from_xyz([0.1] * 20, [2.0] * 20, [0.0] * 20, [0.0] * 20, [1.0] * 20, frame_index=i)
             for i in range(3)]
    out = align(still)
    assert not out.usable and "moving" in out.reason
    assert align(still, AlignConfig(min_speed_mps=0.0)).usable
    # NaN / inf points are dropped: same result as without them
    frames = place(CANON, 2.5, 0.3, 0.1)
    dirty = []
    for f in frames:
        a = np.vstack([f.to_array(), np.array([[np.nan, 1, 0, 0, 1, 1, 0, 0, 0], [0, np.inf, 0, 0, 1, 1, 0, 0, 0]],
                                              np.float32)])
        dirty.append(PointCloud.from_array(a, f.frame_index, f.timestamp))
    a, b = align(frames), align(dirty)
    assert b.usable and np.allclose(concatenate(a.frames).to_array(), concatenate(b.frames).to_array())
    # sparse uniform clutter only: DBSCAN finds no cluster -> unusable, not a crash
    rng = np.random.default_rng(0)
    sparse = [PointCloud.from_xyz(rng.uniform(-3, 3, 2), rng.uniform(0.5, 6, 2), rng.uniform(-1.5, 1.5, 2),
                                  np.ones(2), np.ones(2), frame_index=i) for i in range(10)]
    out = align(sparse)
    assert not out.usable and "DBSCAN" in out.reason and out.user is None


def test_config_round_trip_and_errors():
    cfg = AlignConfig(amplitude_threshold=0.3, dbscan_backend="sklearn")
    assert AlignConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="align.amplitude_threshold"):
        AlignConfig(amplitude_threshold=1.5)
    with pytest.raises(ConfigError, match="align.reference_distance_m"):
        AlignConfig(reference_distance_m=0.0)
    with pytest.raises(ConfigError, match="align.dbscan_backend"):
        AlignConfig(dbscan_backend="gpu")
    with pytest.raises(ConfigError, match="align.eps"):
        AlignConfig.from_dict({"eps": 0.1})
    assert UserPosition.from_spherical(2.0, 0.0, 0.0).y == pytest.approx(2.0)


def test_gesture_outside_the_estimator_windows_is_unusable():
    frames = place(CANON, 8.0, 0.0, 0.0)  # beyond num_range_bins * range_resolution_m = 6.4 m
    out = align(frames)
    assert not out.usable and "window" in out.reason
    assert align(frames, AlignConfig(num_range_bins=256)).usable


def _arm_and_hand(distance_m: float, rng, quantum: float = 0.0) -> tuple[list[PointCloud], float]:
    """A hand (few weak points, fast) ahead of a forearm/upper arm (many strong points, slower,
    0.15-0.35 m behind), all moving: the moving-cloud centroid lies behind the hand."""
    frames = []
    for f in range(20):
        hand = rng.normal([0.0, distance_m, 0.0], 0.02, (4, 3))
        arm = rng.normal([0.0, distance_m + 0.25, -0.1], [0.03, 0.06, 0.05], (16, 3))
        xyz = np.vstack([hand, arm])
        v = np.r_[rng.uniform(1.4, 1.6, 4), rng.uniform(0.3, 0.9, 16)]
        if quantum:
            v = np.round(v / quantum) * quantum
        a = np.r_[np.full(4, 0.2), np.full(16, 1.0)]
        order = np.argsort(np.linalg.norm(xyz, axis=1))  # stored by range, like the TI demo
        frames.append(PointCloud.from_xyz(*xyz[order].T, v[order], a[order], frame_index=f, timestamp=0.05 * f))
    return frames, distance_m


@pytest.mark.parametrize("estimator", ["front", "fastest"])
@pytest.mark.parametrize("distance_m", [1.5, 3.0])
def test_user_estimators_find_the_hand_ahead_of_the_arm(distance_m, estimator):
    frames, hand_m = _arm_and_hand(distance_m, np.random.default_rng(3))
    out = align(frames, AlignConfig(user_estimator=estimator))
    assert out.usable and AlignConfig().user_estimator == "front"
    assert abs(out.user.range_m - hand_m) < 0.03 and abs(out.user.azimuth_deg) < 2 and abs(out.user.elevation_deg) < 2
    # the eq. (rt_centroid) estimate (used by the reprojection) sits behind, in the arm
    assert out.centre.range_m - hand_m > 0.12
    rt = align(frames, AlignConfig(user_estimator="rt_centroid"))
    assert rt.user == rt.centre == out.centre
    # alignment itself does not depend on the user estimator
    assert np.array_equal(rt.points, out.points)


def test_front_estimator_holds_when_the_hand_is_missed_in_some_frames():
    # far away the hand's small RCS is below the threshold in many frames; the fastest point of
    # such a frame is somewhere on the forearm, behind the hand; the near edge of the moving
    # cloud still comes from the frames where the hand was seen
    rng = np.random.default_rng(5)
    d = 5.0
    frames = []
    for f in range(30):
        fore = np.c_[rng.normal(0, 0.02, 16), rng.uniform(d + 0.05, d + 0.35, 16), rng.normal(0, 0.02, 16)]
        v = rng.uniform(0.3, 0.9, 16)
        if f % 3 == 0:  # the hand is seen in every third frame only
            fore = np.vstack([rng.normal([0.0, d, 0.0], 0.02, (4, 3)), fore])
            v = np.r_[rng.uniform(1.4, 1.6, 4), v]
        frames.append(PointCloud.from_xyz(*fore.T, v, np.ones(len(v)), frame_index=f, timestamp=0.05 * f))
    front = align(frames).user
    fastest = align(frames, AlignConfig(user_estimator="fastest")).user
    assert 0 < front.range_m - d < 0.6 * (fastest.range_m - d), (front.range_m, fastest.range_m)
    assert fastest.range_m - d > 0.1
    assert abs(front.azimuth_deg) < 2 and abs(front.elevation_deg) < 2
    with pytest.raises(ConfigError, match="align.user_range_quantile"):
        AlignConfig(user_range_quantile=1.5)


def test_fastest_scatterer_ties_share_the_vote():
    # Doppler quantised so hand and arm tie at the top speed in some frames: the estimate is the
    # mean over the tied points, whatever their storage order (range order would pick the last)
    frames, hand_m = _arm_and_hand(2.0, np.random.default_rng(4), quantum=0.356)
    cfg = AlignConfig(user_estimator="fastest")
    a = align(frames, cfg).user
    rev = [f.select(np.arange(len(f))[::-1]) for f in frames]
    b = align(rev, cfg).user
    assert a.range_m == pytest.approx(b.range_m, abs=1e-9)
    assert abs(a.range_m - hand_m) < 0.05


def test_user_estimator_config():
    assert AlignConfig.from_dict({"user_estimator": "rt_centroid"}).user_estimator == "rt_centroid"
    with pytest.raises(ConfigError, match="align.user_estimator"):
        AlignConfig(user_estimator="median")
