import numpy as np
import pytest

from waveman.configio import ConfigError
from waveman.radar.pointcloud import PointCloud
from waveman.train.data import FeatureSpec, featurize, method_spec, range_angle_images, density_split
from waveman.features import table

import synth


def test_method_inputs_have_the_published_channel_counts():
    assert method_spec("ours").shape == (3, 32, 32) and method_spec("ours").align_method == "paper"
    assert method_spec("baseline").align_method == "none"
    assert method_spec("5d-dcn").shape[0] == 4
    assert method_spec("ts-drspa").features.channels == ("RT", "DT", "HT")
    di = method_spec("di-gesture")
    assert di.kind == "range_angle" and di.shape == (16, 16, 16)
    with pytest.raises(ValueError, match="unknown 'knn'"):
        method_spec("knn")


def test_spec_round_trips_and_rejects_unknown_keys():
    s = method_spec("5d-dcn")
    assert FeatureSpec.from_dict(s.to_dict()) == s
    with pytest.raises(ConfigError, match="spec.colour"):
        FeatureSpec.from_dict({**s.to_dict(), "colour": 1})


def test_unusable_instances_are_flagged_not_raised():
    spec = method_spec("ours")
    rng = np.random.default_rng(0)
    good = synth.instance("push", 2.0, 10.0, 0.0, rng)
    assert featurize(good, spec).usable
    few = featurize(good[:2], spec)
    assert not few.usable and "frames" in few.reason and not few.x.any() and few.x.shape == spec.shape
    empty = featurize([PointCloud.empty(i) for i in range(10)], spec)
    assert not empty.usable and empty.x.shape == spec.shape
    assert not featurize(None, spec).usable
    assert not featurize(["not a frame"] * 6, spec).usable


def test_range_angle_image_puts_a_reflector_in_its_range_and_azimuth_cell():
    spec = method_spec("di-gesture")
    # one moving point at r = 3 m, azimuth +40 deg, in every frame
    az = np.radians(40.0)
    frames = [PointCloud.from_xyz([3 * np.sin(az)], [3 * np.cos(az)], [0.0], [0.5], [1.0]) for _ in range(8)]
    img = range_angle_images(*table.stack(frames), spec)
    assert img.shape == (16, 16, 16) and img.max() == pytest.approx(1.0)
    r_bin = int(3.0 / (6.0 / 16))  # 8
    a_bin = int((40.0 + 70.0) / (140.0 / 16))  # 12
    assert np.unravel_index(img[0].argmax(), img[0].shape) == (r_bin, a_bin)
    # a static reflector is not part of the *dynamic* image
    still = [PointCloud.from_xyz([0.0], [2.0], [0.0], [0.0], [1.0]) for _ in range(8)]
    assert not range_angle_images(*table.stack(still), spec).any()


def test_density_split_halves_by_quantile():
    sparse, dense = density_split(np.arange(10.0), 0.5)
    assert sparse.sum() == 5 and dense.sum() == 5 and not (sparse & dense).any()
    with pytest.raises(ValueError):
        density_split(np.arange(3.0), 1.5)


def test_farther_positions_are_sparser(features):
    d = features.density
    pos = features.meta["position"]
    assert np.median(d[pos == "P1"]) > 2 * np.median(d[pos == "P6"])


def test_the_feature_cache_is_written_even_when_the_features_come_from_the_memo(dataset_path, features, tmp_path):
    """A process pool's workers read the cache the parent filled; a memo hit must not skip it."""
    from waveman.train.data import extract_features

    for folder in ("a", "b"):  # the features are memoised already (the session fixture)
        again = extract_features(dataset_path, method_spec("ours"), cache_dir=tmp_path / folder, progress=False)
        assert again is features
        (cache,) = (tmp_path / folder).glob("*.npz")
        with np.load(cache) as z:
            np.testing.assert_array_equal(z["x"], features.x)
            np.testing.assert_array_equal(z["usable"], features.usable)
    fresh = extract_features(dataset_path, method_spec("ours"), cache_dir=tmp_path / "a", memo=False, progress=False)
    np.testing.assert_array_equal(fresh.x, features.x)  # read back from the file
    assert not list(tmp_path.glob("*/*.tmp.npz"))


def test_farther_and_turned_views_are_spec_fields_that_the_recorded_specs_do_not_carry():
    from dataclasses import replace

    spec = method_spec("ours")
    assert "snr_loss_db" not in spec.to_dict()  # so the cache keys of the recorded instances stay as they were
    assert replace(spec, snr_loss_db=0.0).key() == spec.key()
    far = replace(spec, snr_loss_db=6.0)
    assert far.key() != spec.key() and FeatureSpec.from_dict(far.to_dict()) == far
    for bad in (-1.0, float("nan")):
        with pytest.raises(ConfigError, match="snr_loss_db"):
            replace(spec, snr_loss_db=bad)
    rng = np.random.default_rng(0)
    frames = [PointCloud.from_xyz(f.x, f.y, f.z, f.velocity, f.amplitude, 10.0 + 10 * np.log10(f.amplitude),
                                  frame_index=f.frame_index) for f in synth.instance("push", 2.0, 10.0, 0.0, rng)]
    near, seen_far = featurize(frames, spec), featurize(frames, replace(spec, snr_loss_db=2.0))
    assert near.usable and seen_far.usable and seen_far.density < 0.8 * near.density
    assert not featurize(frames, replace(spec, snr_loss_db=60.0)).usable  # nothing left above the threshold
    assert "yaw_deg" not in spec.to_dict() and replace(spec, yaw_deg=0.0).key() == spec.key()
    with pytest.raises(ConfigError, match="yaw_deg"):
        replace(spec, yaw_deg=91.0)
    turned = featurize(frames, replace(spec, yaw_deg=90.0)).x  # a quarter turn: the lateral track changes
    ch = list(spec.features.channels)
    np.testing.assert_allclose(turned[ch.index("DT")], near.x[ch.index("DT")])  # the Doppler as measured
    assert not np.allclose(turned[ch.index("XT")], near.x[ch.index("XT")])
