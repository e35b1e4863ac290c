"""Training one model (waveman.train.fit): accuracy, bad splits, input checks, determinism, resuming."""

from dataclasses import replace

import numpy as np
import pytest
import torch

import waveman.train.fit as fit_module
from waveman.features.featurize import FeatureSet, extract_features
from waveman.labels import NONE
from waveman.methods import method
from waveman.train.fit import fit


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
    with pytest.raises(ValueError, match="test_idx: indices out of range"):
        fit(features, tr, test_idx=[len(features)], **kw)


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
    # the method's channels plus one: the model is built for the features' channels
    spec = replace(features.spec, features=replace(features.spec.features, channels=("DT", "XT", "YT", "ZT")))
    x = np.concatenate([features.x, features.x[:, 1:2]], axis=1)
    more = FeatureSet(x, features.labels, features.usable, features.density, features.user, spec, features.meta)
    res = fit(more, split[0], test_idx=split[1], method="ours", epochs=1, enhance=False, progress=False, num_threads=1)
    assert res.spec.features.channels == ("DT", "XT", "YT", "ZT")
    assert res.model(torch.from_numpy(x[:2])).shape == (2, len(res.classes))


def test_deterministic_and_resumable(features, split, tmp_path, monkeypatch):
    kw = dict(method="baseline", epochs=4, seed=3, test_idx=split[1], progress=False, num_threads=1)
    a = fit(features, split[0], out_dir=tmp_path / "a", **kw)
    b = fit(features, split[0], **kw)
    assert np.array_equal(a.predictions["prob"], b.predictions["prob"])
    for f in ("config.json", "checkpoint.pt", "metrics.json", "predictions.npz", "model.wvm"):
        assert (tmp_path / "a" / f).is_file()

    # interrupt after the second epoch's checkpoint, then rerun the same call: it resumes
    real, calls = fit_module.os.replace, {"n": 0}

    def flaky(src, dst):
        real(src, dst)
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(fit_module.os, "replace", flaky)
    with pytest.raises(KeyboardInterrupt):
        fit(features, split[0], out_dir=tmp_path / "c", **kw)
    monkeypatch.setattr(fit_module.os, "replace", real)
    c = fit(features, split[0], out_dir=tmp_path / "c", **kw)
    assert [h["epoch"] for h in c.history] == [0, 1, 2, 3]
    assert np.allclose(c.predictions["prob"], a.predictions["prob"], atol=1e-6)
    with pytest.raises(ValueError, match="another configuration"):
        fit(features, split[0], out_dir=tmp_path / "c", **{**kw, "seed": 4})


@pytest.mark.parametrize("name", ["ts-drspa", "di-gesture", "shufflenet-traj", "5d-dcn"])
def test_every_baseline_trains_end_to_end(dataset_path, name):
    fs = extract_features(dataset_path, method(name).spec(), progress=False)
    pos = fs.meta["position"]
    tr = np.flatnonzero(pos == "P1")
    res = fit(fs, tr, method=name, epochs=2, test_idx=np.flatnonzero(pos == "P2"), progress=False, num_threads=1)
    assert 0.0 <= res.metrics["accuracy"] <= 1.0 and len(res.history) == 2
    assert np.isfinite(res.history[-1]["loss"])
    assert res.config.method == name and res.config.model == method(name).model


def test_an_ablation_row_trains_without_the_parts_it_leaves_out(features, split):
    """``alignment`` (Table III): the aligned input, no enhancer, GestureNet without attention."""
    res = fit(features, split[0], method="alignment", epochs=1, test_idx=split[1], progress=False, num_threads=1)
    assert res.enhancer is None and res.enhancer_config is None
    assert (res.config.attention, res.config.enhance, res.config.align_method) == ("none", False, "paper")
    assert res.spec.align_method == "paper"
    attn = [m for n, m in res.model.named_modules() if n.endswith(".attn")]
    assert attn and all(isinstance(m, torch.nn.Identity) for m in attn)  # every block's attention is off


def test_preset_epochs_hold_unless_overridden(features):
    """``epochs=None`` keeps the preset's schedule (quick = 8 epochs); an explicit value wins."""
    fs = features
    tr = np.flatnonzero(fs.meta["position"] == "P1")[:40]
    quick = fit(fs, tr, method="baseline", preset="quick", progress=False, num_threads=1)
    assert len(quick.history) == 8 == quick.config.epochs
    two = fit(fs, tr, method="baseline", preset="quick", epochs=2, progress=False, num_threads=1)
    assert len(two.history) == 2
    with pytest.raises(ValueError, match=r"unknown schedule 'full'.*\['paper', 'quick'\]"):
        fit(fs, tr, method="baseline", preset="full", progress=False, num_threads=1)
