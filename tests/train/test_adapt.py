"""Unsupervised per-session adaptation (waveman.train.adapt) and its hooks in fit / evaluate."""

import numpy as np
import pytest
import torch
from torch import nn

from waveman.configio import ConfigError
from waveman.train.adapt import adapt_batchnorm, centre_sessions, session_ids
from waveman.train.classifier import TrainConfig, evaluate, fit
from waveman.train.data import FeatureSet


def test_centring_removes_a_pattern_common_to_a_session():
    rng = np.random.default_rng(0)
    x = rng.random((12, 3, 4, 5)).astype(np.float32)
    sess = np.array(["a"] * 5 + ["b"] * 7, dtype=object)
    pattern = rng.random((3, 4, 5)).astype(np.float32) * 5
    shifted = x.copy()
    shifted[sess == "b"] += pattern
    out = centre_sessions(shifted, sess)
    np.testing.assert_allclose(out, centre_sessions(x, sess), atol=1e-5)
    for s in ("a", "b"):
        np.testing.assert_allclose(out[sess == s].mean(0), 0.0, atol=1e-5)
    assert shifted[0, 0, 0, 0] == x[0, 0, 0, 0]  # the input is not modified in place


def test_unusable_rows_do_not_enter_the_session_mean():
    x = np.zeros((4, 1, 2, 2), np.float32)
    x[:3] = 1.0
    x[3] = 100.0  # an unusable row (alignment failed): its content is garbage
    out = centre_sessions(x, np.array(["s"] * 4, dtype=object), usable=np.array([True, True, True, False]))
    np.testing.assert_allclose(out[:3], 0.0, atol=1e-6)
    np.testing.assert_allclose(out[3], 99.0, atol=1e-4)


def test_session_ids_are_checked():
    with pytest.raises(ValueError, match="needs the session"):
        session_ids(None, 3)
    with pytest.raises(ValueError, match="2 entries for 3 rows"):
        session_ids(["a", "b"], 3)


def test_adabn_takes_the_statistics_of_the_session_and_leaves_the_model_alone():
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(3, 4, bias=False), nn.BatchNorm1d(4), nn.Dropout(0.5), nn.Linear(4, 2))
    model.eval()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    x = (np.random.default_rng(1).normal(size=(200, 3)) * [1.0, 3.0, 0.5] + [2.0, -1.0, 4.0]).astype(np.float32)
    adapted = adapt_batchnorm(model, x)
    h = x @ model[0].weight.detach().numpy().T
    np.testing.assert_allclose(adapted[1].running_mean.numpy(), h.mean(0), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(adapted[1].running_var.numpy(), h.var(0, ddof=1), rtol=1e-3)
    assert not adapted.training
    for k, v in model.state_dict().items():
        assert torch.equal(v, before[k]), k
    xt = torch.from_numpy(x[:5])
    assert torch.equal(adapted(xt), adapted(xt))  # eval mode: dropout off
    lone = adapt_batchnorm(model, x[:1])  # one row has no variance: the trained statistics stay
    assert torch.equal(lone[1].running_mean, model[1].running_mean)
    assert torch.equal(lone[1].running_var, model[1].running_var)


def test_bad_adapt_mode_names_the_field():
    with pytest.raises(ConfigError, match=r"train\.adapt"):
        TrainConfig(adapt="per-user")
    assert "adapt" not in TrainConfig.for_method("ours").to_dict()  # old configs and jobs stay valid
    assert TrainConfig.for_method("ours", adapt="session").to_dict()["adapt"] == "session"


@pytest.fixture(scope="module")
def adapted(features, split):
    cfg = TrainConfig.for_method("baseline", epochs=8, adapt="session")
    sess = np.asarray(features.meta["position"]).astype(str)
    res = fit(features, split[0], train_config=cfg, sessions=sess, progress=False, num_threads=1)
    return res, sess


def test_fit_needs_the_sessions_and_beats_chance(features, split, adapted):
    with pytest.raises(ValueError, match="needs the session"):
        fit(features, split[0], train_config=TrainConfig.for_method("baseline", epochs=1, adapt="session"),
            progress=False)
    res, sess = adapted
    ev = evaluate(res, features, split[1], sessions=sess)
    chance = 1.0 / len(res.classes)
    assert ev["gesture_accuracy"] > 2.5 * chance, ev["gesture_accuracy"]
    with pytest.raises(ValueError, match="runtime pipeline"):
        res.pipeline()


def test_a_session_wide_gain_and_pattern_change_no_answer(features, split, adapted):
    """Centring removes a pattern common to the session; AdaBN (after a bias-free convolution)
    removes a gain common to it. A plain model's answers do change under the same transform."""
    res, sess = adapted
    s = "P2"
    rows = np.flatnonzero((sess == s) & features.usable)
    pattern = np.random.default_rng(3).random(features.x.shape[1:]).astype(np.float32)
    x = features.x.copy()
    x[rows] = 0.3 * x[rows] + pattern
    moved = FeatureSet.from_arrays(x, features.labels, spec=features.spec, meta=features.meta, usable=features.usable)
    a = evaluate(res, features, rows, sessions=sess)["predictions"]
    b = evaluate(res, moved, rows, sessions=sess)["predictions"]
    np.testing.assert_allclose(a["prob"], b["prob"], atol=2e-3)
    assert (a["pred"] == b["pred"]).all()

    plain = fit(features, split[0], method="baseline", epochs=8, progress=False, num_threads=1)
    pa = evaluate(plain, features, rows)["predictions"]["prob"]
    pb = evaluate(plain, moved, rows)["predictions"]["prob"]
    assert (pa.argmax(1) != pb.argmax(1)).mean() > 0.3  # measured: 82 % of the answers change


def test_augmentation_sees_the_spectrograms_and_the_model_the_centred_ones(features, split, monkeypatch):
    import waveman.train.classifier as classifier

    seen = {"aug_min": [], "model_min": []}

    def spy_augmenter(cfg, fc):
        def aug(xb, gen, density):
            seen["aug_min"].append(float(xb.min()))
            return xb
        return aug

    real_create = classifier.create

    def spy_create(name, **kw):
        model = real_create(name, **kw)
        model.register_forward_pre_hook(lambda m, args: seen["model_min"].append(float(args[0].min())) if m.training
                                        else None)
        return model

    monkeypatch.setattr(classifier, "make_augmenter", spy_augmenter)
    monkeypatch.setattr(classifier, "create", spy_create)
    cfg = TrainConfig.for_method("baseline", epochs=1, adapt="session", augment={"scale": 0.1})
    res = fit(features, split[0], train_config=cfg, sessions=features.meta["position"], progress=False,
              num_threads=1)
    assert len(seen["aug_min"]) == len(seen["model_min"]) > 0
    assert min(seen["aug_min"]) >= 0.0  # counts: the augmenter works before the session mean comes off
    assert min(seen["model_min"]) < 0.0  # the model trains on centred inputs
    assert res.config.adapt == "session"
