import math

import numpy as np
import pytest

from waveman.configio import ConfigError
from waveman.features.spectrogram import CHANNELS, FeatureConfig, spectrogram_batch, spectrograms, time_resample
from waveman.radar.pointcloud import PointCloud


def _frames(points_per_frame, rng, num_frames=10):
    out = []
    for i in range(num_frames):
        n = points_per_frame
        out.append(PointCloud.from_xyz(rng.uniform(-0.5, 0.5, n), rng.uniform(1.0, 2.0, n), rng.uniform(-0.5, 0.5, n),
                                       rng.uniform(-2, 2, n), rng.uniform(0.1, 1, n), frame_index=i))
    return out


def test_shape_dtype_and_channel_order():
    cfg = FeatureConfig(channels=("RT", "DT", "XT", "ZT"), bins=16, time_steps=20)
    s = spectrograms(_frames(20, np.random.default_rng(0)), cfg)
    assert s.shape == (4, 16, 20) and s.dtype == np.float32
    assert np.allclose(s.max(axis=(1, 2)), 1.0)  # "max" normalisation, per channel
    single = spectrograms(_frames(20, np.random.default_rng(0)), cfg.replace(channels=("XT",)))
    assert np.allclose(single[0], s[2])


def test_single_point_lands_in_the_right_bin():
    # one point per frame at range 1.23 m: RT bin floor((1.23-0.9)/1.2*32) = 8 in every column
    cfg = FeatureConfig(channels=("RT", "HT"), bins=32, time_steps=5, normalise="none", weight="amplitude",
                        log_weight=False)
    frames = [PointCloud.from_xyz([0.0], [1.23], [0.0], [0.0], [2.0], frame_index=i) for i in range(5)]
    s = spectrograms(frames, cfg)
    rt = s[0]
    assert np.all(rt.argmax(axis=0) == 8)
    assert np.allclose(rt[8], 2.0) and np.isclose(rt.sum(), 10.0)
    assert np.all(s[1].argmax(axis=0) == 16)  # azimuth 0 deg is the middle of +-25 deg
    counted = spectrograms(frames, cfg.replace(weight="count"))
    assert np.allclose(counted[0][8], 1.0) and np.isclose(counted[0].sum(), 5.0)


def test_matches_histogram2d_reference():
    rng = np.random.default_rng(3)
    frames = _frames(50, rng, num_frames=12)
    cfg = FeatureConfig(channels=tuple(CHANNELS), bins=24, time_steps=12, normalise="none", weight="amplitude",
                        log_weight=False)
    s = spectrograms(frames, cfg)
    for ci, name in enumerate(cfg.channels):
        attr, _, factor = CHANNELS[name]
        edges = cfg.edges(name)
        for t, f in enumerate(frames):
            ref, _ = np.histogram(getattr(f, attr) * factor, bins=edges, weights=f.amplitude)
            # np.histogram closes the last bin on the right; binning here is half-open everywhere
            assert np.allclose(s[ci, :, t], ref, atol=1e-4), (name, t)


def test_time_resample_is_linear():
    h = np.arange(4, dtype=float)[None, :]  # F = 4 frames with values 0..3
    assert np.allclose(time_resample(h, 7), [[0, 0.5, 1, 1.5, 2, 2.5, 3]])
    assert np.allclose(time_resample(h, 4), h)
    assert np.allclose(time_resample(np.array([[5.0]]), 3), [[5, 5, 5]])


def test_bad_input():
    with pytest.raises(ValueError, match="empty"):
        spectrograms([])
    with pytest.raises(ValueError, match="one PointCloud"):
        spectrograms(PointCloud.empty())
    # frames without points: empty columns, no NaN
    s = spectrograms([PointCloud.empty(frame_index=i) for i in range(3)])
    assert s.shape == FeatureConfig().shape and not s.any() and np.isfinite(s).all()
    # NaN / inf coordinates are skipped: same result as without them
    rng = np.random.default_rng(1)
    frames = _frames(10, rng, num_frames=4)
    bad = []
    for f in frames:
        a = f.to_array()
        extra = np.array([[np.nan, 1.5, 0, 0, 1, np.nan, np.nan, np.nan, 0], [np.inf, 1.5, 0, 0, 1, np.inf, 0, 0, 0]],
                         np.float32)
        bad.append(PointCloud.from_array(np.vstack([a, extra]), f.frame_index))
    cfg = FeatureConfig(channels=("XT", "RT", "DT"))
    assert np.allclose(spectrograms(bad, cfg), spectrograms(frames, cfg))
    assert spectrogram_batch([frames, frames], cfg).shape == (2,) + cfg.shape


def test_config_round_trip_and_errors():
    cfg = FeatureConfig.preset("raw")
    assert FeatureConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="features.channels"):
        FeatureConfig(channels=("RT", "QT"))
    with pytest.raises(ConfigError, match="features.bins"):
        FeatureConfig(bins=1)
    with pytest.raises(ConfigError, match="features.x_m"):
        FeatureConfig(x_m=(1.0, -1.0))
    with pytest.raises(ConfigError, match="features.colour"):
        FeatureConfig.from_dict({"colour": 1})
    with pytest.raises(ConfigError, match="preset"):
        FeatureConfig.preset("nope")
    assert math.isclose(FeatureConfig.preset("aligned", 2.0).range_m[0], 1.4)


def test_extract_aligns_then_builds_the_stack():
    import math

    from .synth import canonical_instance, place
    from waveman.features import AlignConfig, extract, extract_batch
    from waveman.features.align import align

    frames = place(canonical_instance("wave"), 3.0, math.radians(20), 0.0)
    spec, al = extract(frames)
    assert al.usable and spec.shape == FeatureConfig().shape
    assert np.allclose(spec, spectrograms(align(frames, AlignConfig(), "paper").frames))
    batch, aligned = extract_batch([frames, frames], method="rigid")
    assert batch.shape == (2,) + FeatureConfig().shape and all(a.method == "rigid" for a in aligned)


def test_snr_channel_bins_the_points_snr_and_leaves_older_specs_unchanged():
    # every point at 12.3 dB: bin floor(12.3 / 32 * 32) = 12 of the default 0-32 dB window
    frames = [PointCloud.from_xyz([0.0, 0.1], [1.5, 1.5], [0.0, 0.0], [0.0, 0.0], [1.0, 1.0], snr=[12.3, 12.3],
                                  frame_index=i) for i in range(4)]
    s = spectrograms(frames, FeatureConfig(channels=("ST",), time_steps=4, normalise="none"))
    assert np.all(s[0].argmax(axis=0) == 12) and np.isclose(s.sum(), 8.0)
    # a spec without ST writes neither SNR field, so its key (and every saved cache and job) stays as it was
    assert not {"snr_db", "snr_reference"} & set(FeatureConfig().to_dict())
    st = FeatureConfig(channels=("DT", "ST"), snr_reference="session")
    assert FeatureConfig.from_dict(st.to_dict()) == st and st.to_dict()["snr_reference"] == "session"
    with pytest.raises(ConfigError, match="needs the ST channel"):
        FeatureConfig(snr_reference="session")
    with pytest.raises(ConfigError, match="snr_reference"):
        FeatureConfig(channels=("ST",), snr_reference="frame")
