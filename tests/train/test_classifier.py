import numpy as np
import pytest
import torch

from waveman.labels import NONE
from waveman.train.classifier import TrainConfig, fit
from waveman.train.data import FeatureSet, extract_features, method_spec

from conftest import SEEN, TINY_ENH


def test_quick_training_beats_chance_by_a_wide_margin(trained):
    # 5 gestures: chance is 0.2 on unseen positions; aligned features generalise across positions
    m = trained.metrics
    assert m["gesture_accuracy"] > 0.6, m
    assert set(m["per_position"]) == {"P2", "P4", "P6"}
    p = trained.predictions
    assert p["prob"].shape == (len(p["index"]), len(trained.classes))
    assert np.allclose(p["prob"][p["usable"]].sum(1), 1.0, atol=1e-5)
    # the reported accuracy is the one on the saved predictions
    assert m["accuracy"] == pytest.approx(float((p["pred"] == p["true"]).mean()))
    assert trained.classes[-1] == NONE  # reject motions learnt as a class
    assert trained.enhancer is not None


def test_bad_splits_fail_before_training(features, split):
    tr, te = split
    kw = dict(method="baseline", epochs=1, progress=False, num_threads=1)
    with pytest.raises(ValueError, match="train split is empty"):
        fit(features, [], **kw)
    one = tr[features.labels[tr] == "push"]
    with pytest.raises(ValueError, match="single class"):
        fit(features, one, labels=["push"], **kw)
    no_wave = tr[features.labels[tr] != "wave"]
    with pytest.raises(ValueError, match=r"no sample of class\(es\) \['wave'\]"):
        fit(features, no_wave, **kw)
    with pytest.raises(ValueError, match="test split is empty"):
        fit(features, tr, test_idx=[], **kw)


def test_mismatched_channel_counts_fail_before_training(features, split):
    with pytest.raises(ValueError, match="expects 4 channels"):
        fit(features, split[0], method="5d-dcn", epochs=1, progress=False)
    bad = FeatureSet(features.x[:, :2], features.labels, features.usable, features.density, features.user,
                     features.spec, features.meta)
    with pytest.raises(ValueError, match="mismatched channel count"):
        fit(bad, split[0], method="ours", epochs=1, progress=False)
    with pytest.raises(ValueError, match="reads 'range_angle' input"):
        fit(features, split[0], method="di-gesture", epochs=1, progress=False)


def test_features_with_more_channels_than_the_method_train_a_model_for_them(features, split):
    from dataclasses import replace

    # the method's channels plus one: the model is built for the features' channels
    spec = replace(features.spec, features=replace(features.spec.features, channels=("DT", "XT", "YT", "ZT")))
    x = np.concatenate([features.x, features.x[:, 1:2]], axis=1)
    more = FeatureSet(x, features.labels, features.usable, features.density, features.user, spec, features.meta)
    res = fit(more, split[0], test_idx=split[1], method="ours", epochs=1, enhance=False, progress=False, num_threads=1)
    assert res.spec.features.channels == ("DT", "XT", "YT", "ZT")
    assert res.model(torch.from_numpy(x[:2])).shape == (2, len(res.classes))


def test_deterministic_and_resumable(features, split, tmp_path, monkeypatch):
    import waveman.train.classifier as C

    kw = dict(method="baseline", epochs=4, seed=3, test_idx=split[1], progress=False, num_threads=1)
    a = fit(features, split[0], out_dir=tmp_path / "a", **kw)
    b = fit(features, split[0], **kw)
    assert np.array_equal(a.predictions["prob"], b.predictions["prob"])
    for f in ("config.json", "checkpoint.pt", "metrics.json", "predictions.npz", "model.wvm"):
        assert (tmp_path / "a" / f).is_file()

    # interrupt after the second epoch's checkpoint, then rerun the same call: it resumes
    real, calls = C.os.replace, {"n": 0}

    def flaky(src, dst):
        real(src, dst)
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(C.os, "replace", flaky)
    with pytest.raises(KeyboardInterrupt):
        fit(features, split[0], out_dir=tmp_path / "c", **kw)
    monkeypatch.setattr(C.os, "replace", real)
    c = fit(features, split[0], out_dir=tmp_path / "c", **kw)
    assert [h["epoch"] for h in c.history] == [0, 1, 2, 3]
    assert np.allclose(c.predictions["prob"], a.predictions["prob"], atol=1e-6)
    with pytest.raises(ValueError, match="another configuration"):
        fit(features, split[0], out_dir=tmp_path / "c", **{**kw, "seed": 4})


@pytest.mark.parametrize("method", ["ts-drspa", "di-gesture", "shufflenet-traj", "5d-dcn"])
def test_every_baseline_trains_end_to_end(dataset_path, method):
    fs = extract_features(dataset_path, method_spec(method), progress=False)
    pos = fs.meta["position"]
    tr = np.flatnonzero(pos == "P1")
    res = fit(fs, tr, method=method, epochs=2, test_idx=np.flatnonzero(pos == "P2"), progress=False, num_threads=1)
    assert 0.0 <= res.metrics["accuracy"] <= 1.0 and len(res.history) == 2
    assert np.isfinite(res.history[-1]["loss"])


def test_train_config_validation():
    from waveman.configio import ConfigError

    with pytest.raises(ConfigError, match="train.epochs"):
        TrainConfig.for_method("ours", epochs=0)
    with pytest.raises(ValueError, match="unknown 'magic'"):
        TrainConfig.for_method("magic")
    assert TrainConfig.for_method("baseline").attention == "none"
    cfg = TrainConfig.for_method("ours")
    assert (cfg.epochs, cfg.batch_size, cfg.lr) == (70, 64, 1e-3)  # Section IV-D-2


def test_preset_epochs_hold_unless_overridden(features):
    """``epochs=None`` keeps the preset's schedule (quick = 8 epochs); an explicit value wins."""
    fs = features
    tr = np.flatnonzero(fs.meta["position"] == "P1")[:40]
    quick = fit(fs, tr, method="baseline", preset="quick", progress=False, num_threads=1)
    assert len(quick.history) == 8 == quick.config.epochs
    two = fit(fs, tr, method="baseline", preset="quick", epochs=2, progress=False, num_threads=1)
    assert len(two.history) == 2


# -- views of the training instances (TrainConfig.far_views_db, yaw_views_deg) -----------------------

def test_views_are_checked_and_left_out_of_the_config_when_off():
    from waveman.configio import ConfigError

    for bad in ([-3.0], [0.0], [float("nan")], [6.0, 6.0], [True]):
        with pytest.raises(ConfigError, match="far_views_db"):
            TrainConfig.for_method("ours", far_views_db=bad)
    assert "far_views_db" not in TrainConfig.for_method("ours").to_dict()
    for bad in ([0.0], [95.0], [15.0, 15.0]):
        with pytest.raises(ConfigError, match="yaw_views_deg"):
            TrainConfig.for_method("ours", yaw_views_deg=bad)
    assert "yaw_views_deg" not in TrainConfig.for_method("ours").to_dict()
    cfg = TrainConfig.for_method("ours", far_views_db=[3.0, 6.0])
    assert cfg.to_dict()["far_views_db"] == [3.0, 6.0] and TrainConfig.from_dict(cfg.to_dict()) == cfg


@pytest.fixture(scope="module")
def snr_dataset(tmp_path_factory):
    """The synthetic instances with an SNR per point (the simulator's own are 0 dB): 10 log10 of the
    amplitude, 10 dB up, so every view of a few dB keeps some of each instance."""
    import synth
    from waveman.io.dataset import Sample, write_dataset
    from waveman.radar.pointcloud import PointCloud

    out = []
    for s in synth.samples(per_cell=3, positions=("P1", "P3"), seed=1):
        frames = [PointCloud.from_xyz(f.x, f.y, f.z, f.velocity, f.amplitude, 10.0 + 10 * np.log10(f.amplitude),
                                      frame_index=f.frame_index, timestamp=f.timestamp) for f in s.frames]
        out.append(Sample(frames, s.meta))
    return write_dataset(tmp_path_factory.mktemp("snr") / "snr.h5", out)


def test_training_shows_each_row_as_recorded_or_as_one_farther_view(snr_dataset, monkeypatch, tmp_path):
    import waveman.train.classifier as classifier
    from dataclasses import replace

    spec = method_spec("baseline")
    fs = extract_features(snr_dataset, spec, progress=False)
    far = extract_features(snr_dataset, replace(spec, snr_loss_db=4.0), progress=False)
    assert far.usable.all() and (far.density < fs.density).all()  # every instance keeps some, never all
    seen = []

    def spy_augmenter(cfg, fc):
        def aug(xb, gen, density):
            seen.append((xb.numpy().copy(), density.numpy().copy()))
            return xb
        return aug

    monkeypatch.setattr(classifier, "make_augmenter", spy_augmenter)
    tr = np.flatnonzero(fs.meta["position"] == "P1")
    cfg = TrainConfig.for_method("baseline", epochs=3, augment={"scale": 0.1}, far_views_db=[4.0])
    fit(fs, tr, train_config=cfg, progress=False, num_threads=1, cache_dir=tmp_path)
    rows = np.concatenate([b for b, _ in seen])
    dens = np.concatenate([d for _, d in seen])
    flat = rows.reshape(len(rows), -1)
    gap = [np.abs(flat[:, None] - v.x[tr].reshape(len(tr), -1)[None]).max(-1) for v in (fs, far)]
    rec = [g.min(1) == 0 for g in gap]
    assert (rec[0] ^ rec[1]).all()  # every row shown is one or the other, never a mix
    assert 0.35 < rec[1].mean() < 0.65  # with equal odds (3 epochs of every row)
    j = gap[1].argmin(1)[rec[1]]  # a farther row comes with the farther view's density
    np.testing.assert_allclose(dens[rec[1]], far.density[tr][j], rtol=1e-6)
    assert list(tmp_path.glob("*.npz"))  # the view's features were cached where asked
    with pytest.raises(ValueError, match="point clouds"):  # bare arrays have no point clouds to attenuate
        fit({"x": fs.x, "labels": fs.labels}, tr, train_config=cfg, progress=False, num_threads=1)
