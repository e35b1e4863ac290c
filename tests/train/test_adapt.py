"""Unsupervised per-session adaptation (waveman.train.adapt) and its hooks in fit / evaluate."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import nn

import waveman.train.fit as fit_module
import waveman.train.predict as predict_module
from waveman.configio import ConfigError
from waveman.features.featurize import FeatureSet
from waveman.features.spectrogram import FeatureConfig, spectrograms
from waveman.radar.pointcloud import PointCloud
from waveman.train.adapt import (ADAPT_MODES, adapt_batchnorm, balanced_assignment, centre_sessions,
                                 confident_pseudo_labels, propagate, reference_features, reference_snr,
                                 self_train_pooled, session_ids, session_pseudo_labels)
from waveman.train.config import TrainConfig
from waveman.train.fit import fit
from waveman.train.predict import evaluate, predict_proba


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
    assert ADAPT_MODES == ("none", "online", "self-pooled", "co-pooled")
    for bad in ("per-user", "session", "self"):  # "session" and "self": measured, not adopted
        with pytest.raises(ConfigError, match=r"train\.adapt: '.*' is not one of \['none', 'online', 'self-pooled'"):
            TrainConfig(adapt=bad)
    assert "adapt" not in TrainConfig.for_method("ours").to_dict()  # old configs and jobs stay valid
    assert TrainConfig.for_method("ours", adapt="self-pooled").to_dict()["adapt"] == "self-pooled"


@pytest.fixture(scope="module")
def adapted(features, split):
    """A model trained on session-centred inputs (every adapt mode trains the same way)."""
    cfg = TrainConfig.for_method("baseline", epochs=8, adapt="self-pooled")
    sess = np.asarray(features.meta["position"]).astype(str)
    res = fit(features, split[0], train_config=cfg, sessions=sess, progress=False, num_threads=1)
    return res, sess


def _centred_adabn(model, fs, rows, sess):
    """Steps 1-2 of waveman.train.adapt on the rows of one session: centring, then AdaBN."""
    xs = centre_sessions(fs.x[rows], sess[rows], fs.usable[rows])
    return predict_proba(adapt_batchnorm(model, xs), xs)


def test_fit_needs_the_sessions_and_beats_chance(features, split, adapted):
    with pytest.raises(ValueError, match="needs the session"):
        fit(features, split[0], train_config=TrainConfig.for_method("baseline", epochs=1, adapt="self-pooled"),
            progress=False)
    res, sess = adapted
    ev = evaluate(res, features, split[1], sessions=sess)
    chance = 1.0 / len(res.classes)
    assert ev["gesture_accuracy"] > 2.5 * chance, ev["gesture_accuracy"]
    with pytest.raises(ValueError, match="adapted to the whole test set at once"):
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
    a = _centred_adabn(res.model, features, rows, sess)
    b = _centred_adabn(res.model, moved, rows, sess)
    np.testing.assert_allclose(a, b, atol=2e-3)
    assert (a.argmax(1) == b.argmax(1)).all()

    plain = fit(features, split[0], method="baseline", epochs=8, progress=False, num_threads=1)
    pa = evaluate(plain, features, rows)["predictions"]["prob"]
    pb = evaluate(plain, moved, rows)["predictions"]["prob"]
    assert (pa.argmax(1) != pb.argmax(1)).mean() > 0.3  # measured: 82 % of the answers change


def test_augmentation_sees_the_spectrograms_and_the_model_the_centred_ones(features, split, monkeypatch):
    seen = {"aug_min": [], "model_min": []}

    def spy_augmenter(cfg, fc):
        def aug(xb, gen, density):
            seen["aug_min"].append(float(xb.min()))
            return xb
        return aug

    real_create = fit_module.create

    def spy_create(name, **kw):
        model = real_create(name, **kw)
        model.register_forward_pre_hook(lambda m, args: seen["model_min"].append(float(args[0].min())) if m.training
                                        else None)
        return model

    monkeypatch.setattr(fit_module, "make_augmenter", spy_augmenter)
    monkeypatch.setattr(fit_module, "create", spy_create)
    cfg = TrainConfig.for_method("baseline", epochs=1, adapt="self-pooled", augment={"scale": 0.1})
    res = fit(features, split[0], train_config=cfg, sessions=features.meta["position"], progress=False,
              num_threads=1)
    assert len(seen["aug_min"]) == len(seen["model_min"]) > 0
    assert min(seen["aug_min"]) >= 0.0  # counts: the augmenter works before the session mean comes off
    assert min(seen["model_min"]) < 0.0  # the model trains on centred inputs
    assert res.config.adapt == "self-pooled"


# -- self-training (adapt="self-pooled", "co-pooled") -----------------------------------------------------

def test_balanced_assignment_undoes_a_bias_common_to_the_session():
    """Every row's scores carry the same pull towards class 0 (argmax answers 0 for 90 % of them);
    the balanced assignment gives each class its N/K share back and recovers the true classes."""
    rng = np.random.default_rng(0)
    n, k = 200, 4
    true = np.repeat(np.arange(k), n // k)
    logits = 1.5 * np.eye(k)[true] + rng.normal(0, 0.3, (n, k))
    logits[:, 0] += 2.0
    prob = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    assert (prob.argmax(1) == 0).mean() > 0.7
    q = balanced_assignment(prob)
    np.testing.assert_allclose(q.sum(1), 1.0, atol=1e-9)
    np.testing.assert_allclose(q.sum(0), n / k, rtol=1e-3)
    assert (q.argmax(1) == true).mean() > 0.95


def test_confident_pseudo_labels_keep_the_surest_share_of_each_class():
    q = np.array([[0.9, 0.1], [0.6, 0.4], [0.8, 0.2], [0.3, 0.7], [0.1, 0.9], [0.45, 0.55]])
    rows, lab = confident_pseudo_labels(q, keep=0.5)
    assert rows.tolist() == [0, 4] and lab.tolist() == [0, 1]  # class 0: rows 0, 1, 2 -> 1 kept; class 1: 3, 4, 5
    rows, lab = confident_pseudo_labels(q, keep=1.0)
    assert rows.tolist() == list(range(6)) and lab.tolist() == [0, 0, 0, 1, 1, 1]


def _blobs(rng, n, angle=0.0, scale=(1.0, 1.0)):
    """Four Gaussian classes on a square, optionally rotated and stretched (a new session's geometry)."""
    centres = np.array([[2.0, 0.0], [0.0, 2.0], [-2.0, 0.0], [0.0, -2.0]])
    y = np.repeat(np.arange(4), n // 4)
    x = centres[y] + rng.normal(0, 0.6, (len(y), 2))
    c, s = np.cos(angle), np.sin(angle)
    x = (x @ np.array([[c, -s], [s, c]]).T) * scale
    return x.astype(np.float32), y


@pytest.fixture(scope="module")
def blob_model():
    rng = np.random.default_rng(0)
    xtr, ytr = _blobs(rng, 800)
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(2, 32, bias=False), nn.BatchNorm1d(32), nn.ReLU(), nn.Linear(32, 4))
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(200):
        loss = nn.functional.cross_entropy(model(torch.from_numpy(xtr)), torch.from_numpy(ytr))
        opt.zero_grad(); loss.backward(); opt.step()
    return model.eval(), xtr, ytr


def _acc(m, x, y):
    with torch.no_grad():
        return float((m(torch.from_numpy(x)).argmax(1).numpy() == y).mean())


def test_pooled_self_training_learns_from_every_session(blob_model):
    """Three sessions rotated by 25-35 degrees: one copy fine-tuned on their pooled pseudo-labels
    answers each of them better than AdaBN alone (measured: 79.8 -> 88.5 %), and leaves the trained
    model as it was."""
    model, xtr, ytr = blob_model
    before = {k: v.clone() for k, v in model.state_dict().items()}
    sessions = [_blobs(np.random.default_rng(10 + i), 200, angle=np.deg2rad(a), scale=(1.0, 0.7))
                for i, a in enumerate((25, 30, 35))]
    kw = dict(lr=5e-3, epochs=10, seed=3)
    pooled = self_train_pooled(model, [x for x, _ in sessions], xtr[::4], ytr[::4], **kw)
    a_bn = np.mean([_acc(adapt_batchnorm(model, x), x, y) for x, y in sessions])
    a_st = np.mean([_acc(adapt_batchnorm(pooled, x), x, y) for x, y in sessions])
    assert a_st > a_bn + 0.03, (a_bn, a_st)
    for k, v in model.state_dict().items():
        assert torch.equal(v, before[k]), k
    again = self_train_pooled(model, [x for x, _ in sessions], xtr[::4], ytr[::4], **kw)  # the same seed, the same copy
    for (k, v), w in zip(pooled.state_dict().items(), again.state_dict().values()):
        assert torch.equal(v, w), k


def test_a_session_under_two_rows_per_class_gives_no_pseudo_labels(blob_model):
    """Too few rows to balance over the classes: the session adds nothing to the pool of pooled
    self-training; two rows per class are enough, and the balanced assignment gives each class two."""
    model, xtr, ytr = blob_model
    xs, _ = _blobs(np.random.default_rng(1), 400, angle=np.deg2rad(30), scale=(1.0, 0.7))
    two_each = xs[[0, 1, 100, 101, 200, 201, 300, 301]]  # 4 classes: two rows of each
    rows, lab = session_pseudo_labels(model, two_each[:7])
    assert rows.size == 0 and lab.size == 0
    rows, lab = session_pseudo_labels(model, two_each, keep=1.0)
    assert rows.tolist() == list(range(8)) and np.bincount(lab, minlength=4).tolist() == [2, 2, 2, 2]  # balanced


def test_evaluate_self_trains_on_the_pooled_sessions_without_touching_the_model(features, split, adapted):
    res, sess = adapted
    te = split[1]
    state = {k: v.clone() for k, v in res.model.state_dict().items()}
    b = evaluate(res, features, te, sessions=sess)
    assert b["gesture_accuracy"] > 2.5 / len(res.classes), b["gesture_accuracy"]
    for k, v in res.model.state_dict().items():
        assert torch.equal(v, state[k]), k
    # the fine-tuned copy answers, not the trained model after centring and AdaBN alone
    p = b["predictions"]
    ok = p["usable"]
    for s in np.unique(sess[te][ok]):
        rows = ok & (sess[te] == s)
        alone = _centred_adabn(res.model, features, te[rows], sess)
        assert np.abs(p["prob"][rows] - alone).max() > 1e-3, s
    c = evaluate(res, features, te, sessions=sess)
    np.testing.assert_array_equal(b["predictions"]["prob"], c["predictions"]["prob"])


def _teacher(rng, y, right=0.7, k=4):
    """A second view's probabilities, right on a ``right`` share of the rows, its errors independent
    of the model's: the sure class gets 0.7, the others 0.1 each."""
    sure = np.where(rng.random(len(y)) < right, y, (y + rng.integers(1, k, len(y))) % k)
    p = np.full((len(y), k), 0.3 / (k - 1))
    p[np.arange(len(y)), sure] = 0.7
    return p


def test_co_training_labels_with_both_views_and_the_copy_answers_alone(blob_model):
    """Three sessions rotated by 30-40 degrees and a teacher right on 70 % of the rows, its errors
    independent of the model's: with the teacher multiplied into the pseudo-labels, the copy
    (answering alone) beats both pooled self-training on its own answers and the teacher
    (measured: AdaBN 66.5 %, self-pooled 73.3 %, co-trained 80.0 %)."""
    model, xtr, ytr = blob_model
    sessions = [_blobs(np.random.default_rng(20 + i), 200, angle=np.deg2rad(a), scale=(1.0, 0.7))
                for i, a in enumerate((30, 35, 40))]
    priors = [_teacher(np.random.default_rng(5 + i), y) for i, (_, y) in enumerate(sessions)]
    kw = dict(lr=5e-3, epochs=10, seed=3)
    xs = [x for x, _ in sessions]
    alone = self_train_pooled(model, xs, xtr[::4], ytr[::4], **kw)
    co = self_train_pooled(model, xs, xtr[::4], ytr[::4], priors=priors, **kw)
    a_bn, a_self, a_co = (np.mean([_acc(adapt_batchnorm(m, x), x, y) for x, y in sessions]) for m in (model, alone, co))
    assert a_co > a_self + 0.04 and a_co > 0.7 + 0.05, (a_bn, a_self, a_co)  # better than either view alone
    with pytest.raises(ValueError, match="priors"):
        self_train_pooled(model, xs, xtr[::4], ytr[::4], priors=priors[:2], **kw)
    with pytest.raises(ValueError, match="prior has shape"):
        session_pseudo_labels(model, xs[0], prior=priors[0][:10])


def test_evaluate_co_pooled_needs_its_teacher(features, split, adapted, monkeypatch):
    res, sess = adapted
    co = replace(res, config=replace(res.config, adapt="co-pooled"))
    te = split[1]
    with pytest.raises(ValueError, match="teacher"):
        evaluate(co, features, te, sessions=sess)
    with pytest.raises(ValueError, match="teacher"):  # self-pooled takes no teacher
        evaluate(res, features, te, sessions=sess, teacher=np.ones((len(te), len(res.classes))))
    with pytest.raises(ValueError, match="shape"):
        evaluate(co, features, te, sessions=sess, teacher=np.ones((len(te) - 1, len(res.classes))))
    # each session's rows of the teacher reach the pooled self-training (its effect: the test above);
    # a row the teacher could not use (zeros) is left to the model
    seen = {}
    real = predict_module.self_train_pooled

    def spy(model, sessions, *a, priors=None, **kw):
        seen["x"], seen["priors"] = sessions, priors
        return real(model, sessions, *a, priors=priors, **kw)

    monkeypatch.setattr(predict_module, "self_train_pooled", spy)
    teacher = np.random.default_rng(0).dirichlet(np.ones(len(res.classes)), len(te))
    teacher[0] = 0.0
    evaluate(co, features, te, sessions=sess, teacher=teacher)
    use = features.usable[te]
    names = np.unique(sess[te][use])
    want = np.where(teacher.sum(1, keepdims=True) > 0, teacher, 1.0)
    assert len(seen["priors"]) == len(names) == len(seen["x"])
    for s_, pr, x in zip(names, seen["priors"], seen["x"]):
        np.testing.assert_allclose(pr, want[use & (sess[te] == s_)])
        assert len(pr) == len(x)


def test_self_training_options_are_checked_and_reach_the_pooled_self_training(features, split, adapted, monkeypatch):
    for bad in (dict(self_train_keep=0.0), dict(self_train_keep=1.5), dict(self_train_epochs=0),
                dict(self_train_epochs=2.5)):
        with pytest.raises(ConfigError, match=r"train\.self_train_"):
            TrainConfig(**bad)
    d = TrainConfig.for_method("ours", adapt="co-pooled").to_dict()
    assert not {"self_train_keep", "self_train_epochs"} & set(d)  # old configs and jobs stay valid
    d = TrainConfig.for_method("ours", adapt="self-pooled", self_train_keep=0.8, self_train_epochs=8).to_dict()
    assert (d["self_train_keep"], d["self_train_epochs"]) == (0.8, 8)
    assert TrainConfig.from_dict(d).self_train_keep == 0.8
    res, sess = adapted
    seen = []
    real = predict_module.self_train_pooled

    def spy(*a, **kw):
        seen.append((kw["keep"], kw["epochs"], kw["lr"]))
        return real(*a, **kw)

    monkeypatch.setattr(predict_module, "self_train_pooled", spy)
    runs = {}
    for keep, epochs in ((0.5, 3), (1.0, 1)):
        cfg = replace(res.config, adapt="self-pooled", self_train_keep=keep, self_train_epochs=epochs)
        runs[keep] = evaluate(replace(res, config=cfg), features, split[1], sessions=sess)["predictions"]["prob"]
    lr = res.config.lr * 0.5  # SELF_TRAIN_LR_SCALE
    assert seen == [(0.5, 3, lr), (1.0, 1, lr)]
    assert np.abs(runs[0.5] - runs[1.0]).max() > 1e-3  # another pool and schedule: other fine-tuned answers


def _snr_rows(level_db, rng, n=40):
    """ST spectrograms (n, 1, 32, 8) of a session at ``level_db``: "bright" rows 1.5 dB above it,
    "dim" rows 1.5 dB below, each point +-1 dB of scatter."""
    cfg = FeatureConfig(channels=("ST",), time_steps=8)
    y = np.arange(n) % 2  # 1: bright
    rows = []
    for k in y:
        frames = [PointCloud.from_xyz(np.zeros(20), np.full(20, 1.5), np.zeros(20), np.zeros(20), np.ones(20),
                                      snr=level_db + (1.5 if k else -1.5) + rng.uniform(-1, 1, 20), frame_index=f)
                  for f in range(8)]
        rows.append(spectrograms(frames, cfg))
    return np.stack(rows), y


def test_snr_referencing_removes_the_sessions_level_and_keeps_the_difference_between_gestures():
    rng = np.random.default_rng(0)
    (xa, ya), (xb, yb) = _snr_rows(11.0, rng), _snr_rows(7.0, rng)  # session B 4 dB weaker (farther)
    x = np.concatenate([xa, xb])
    sess = np.array(["A"] * len(xa) + ["B"] * len(xb), dtype=object)
    ref, shifts = reference_snr(x, sess, channel=0)
    assert shifts["B"] - shifts["A"] == 4  # 1-dB bins
    assert np.allclose(ref.sum(axis=(1, 2, 3)), x.sum(axis=(1, 2, 3)))  # moved, not cut: all inside the window

    def centroid_accuracy(z):  # trained on session A, tested on session B
        za, zb = z[sess == "A"].reshape(len(xa), -1), z[sess == "B"].reshape(len(xb), -1)
        c = np.stack([za[ya == k].mean(0) for k in (0, 1)])
        return np.mean(np.argmin(((zb[:, None] - c[None]) ** 2).sum(-1), 1) == yb)

    assert centroid_accuracy(x) <= 0.6  # absolute SNR: B's bright rows look like A's dim ones
    assert centroid_accuracy(ref) >= 0.95


def test_snr_referenced_models_need_sessions_and_stay_off_the_runtime(features, split):
    spec = features.spec
    spec = replace(spec, features=spec.features.replace(channels=spec.features.channels + ("ST",),
                                                         snr_reference="session"))
    x = np.concatenate([features.x, features.x[:, :1]], axis=1)  # any values: only the checks are tested
    fs = replace(features, x=x, spec=spec)
    cfg = TrainConfig.for_method("baseline", epochs=1)
    with pytest.raises(ValueError, match="snr_reference='session' needs the session"):
        fit(fs, split[0], train_config=cfg, progress=False, num_threads=1)
    res = fit(fs, split[0], train_config=cfg, sessions=np.asarray(fs.meta["position"]).astype(str),
              progress=False, num_threads=1)
    with pytest.raises(ValueError, match="no session statistics to start from"):
        res.pipeline()  # trained without adapt="online", the bundle would not know a session's SNR level


def test_reference_features_shifts_only_the_snr_channel_and_only_when_the_spec_asks():
    rng = np.random.default_rng(2)
    (xa, _), (xb, _) = _snr_rows(11.0, rng, n=6), _snr_rows(7.0, rng, n=6)
    st = np.concatenate([xa, xb])  # (12, 1, 32, 8)
    dt = rng.random(st.shape).astype(np.float32)
    sess = ["A"] * len(xa) + ["B"] * len(xb)
    plain = FeatureSet.from_arrays(np.concatenate([dt, st], axis=1), ["push"] * len(sess))
    assert reference_features(plain, None) is plain  # no snr_reference: the features as they are
    fc = FeatureConfig(channels=("DT", "ST"), time_steps=8, snr_reference="session")
    fs = replace(plain, spec=replace(plain.spec, features=fc))
    out = reference_features(fs, sess)
    want, shifts = reference_snr(fs.x, np.asarray(sess, object), channel=1)
    assert shifts["B"] - shifts["A"] == 4
    np.testing.assert_array_equal(out.x, want)
    np.testing.assert_array_equal(out.x[:, 0], dt[:, 0])  # the other channels untouched
    np.testing.assert_array_equal(fs.x[:, 1], st[:, 0])  # a new FeatureSet: the input is left alone
    with pytest.raises(ValueError, match="snr_reference='session' needs the session"):
        reference_features(fs, None)


def _noisy_session(rng, n=120, k=4, right=0.6, offset=0.0):
    """One session of ``k`` gestures repeated ``n // k`` times: inputs in tight clusters per
    gesture (a person repeating a gesture). The answers are right and sure (0.7) on a ``right``
    share of the rows; on the others a wrong class narrowly leads (0.45 against 0.35 for the
    right one)."""
    y = np.repeat(np.arange(k), n // k)
    centres = rng.normal(0, 1, (k, 6, 8))
    x = (centres[y] + 0.3 * rng.normal(0, 1, (len(y), 6, 8)) + offset).astype(np.float32)
    wrong = rng.random(len(y)) >= right
    other = (y + rng.integers(1, k, len(y))) % k
    prob = np.full((len(y), k), 0.3 / (k - 1))
    prob[np.arange(len(y)), y] = 0.7
    prob[wrong] = 0.2 / (k - 2)
    prob[wrong, y[wrong]] = 0.35
    prob[wrong, other[wrong]] = 0.45
    return x, y, prob


def test_propagation_lets_a_repetitions_neighbours_outvote_its_wrong_answer():
    """Each row's 5 nearest repetitions are mostly of its own gesture and mostly answered right, so
    one step of smoothing corrects most of the wrong answers (measured: 57 % -> 100 %)."""
    rng = np.random.default_rng(0)
    x, y, prob = _noisy_session(rng)
    q = propagate(prob, x, np.array(["a"] * len(y), object), k=5, alpha=0.5)
    assert q.shape == prob.shape and q.dtype == np.float32
    np.testing.assert_allclose(q.sum(1), 1.0, atol=1e-5)
    before, after = (prob.argmax(1) == y).mean(), (q.argmax(1) == y).mean()
    assert before < 0.7 and after > 0.85, (before, after)
    # a small weight leaves the answers as they were
    q_lo = propagate(prob, x, np.array(["a"] * len(y), object), k=5, alpha=0.1)
    assert (q_lo.argmax(1) == prob.argmax(1)).all()


def test_propagation_stays_within_a_session_and_keeps_a_lone_row():
    """Two sessions of the same inputs but opposite answers: neighbours are drawn from a row's own
    session only, whatever the other session holds. A session offset (a gain common to it) does not
    change its neighbourhoods: the inputs are centred per session."""
    rng = np.random.default_rng(1)
    x, y, prob = _noisy_session(rng, right=1.0)
    two_x = np.concatenate([x, x + 5.0])
    two_p = np.concatenate([prob, prob[:, ::-1]])
    sess = np.array(["a"] * len(y) + ["b"] * len(y), object)
    q = propagate(two_p, two_x, sess, k=5, alpha=0.5)
    np.testing.assert_allclose(q[:len(y)], propagate(prob, x, sess[:len(y)], k=5, alpha=0.5), atol=1e-6)
    assert (q[:len(y)].argmax(1) == y).all() and (q[len(y):].argmax(1) == 3 - y).all()
    lone = propagate(prob[:1], x[:1], np.array(["c"], object), k=5)
    np.testing.assert_allclose(lone, prob[:1], atol=1e-6)
    for bad in (dict(k=0), dict(k=2.5), dict(k=3, alpha=1.0), dict(k=3, alpha=0.0)):
        with pytest.raises(ValueError, match="propagate"):
            propagate(prob, x, sess[:len(y)], **bad)
    with pytest.raises(ValueError, match="propagate"):
        propagate(prob, x[:-1], sess[:len(y)], k=3)


def test_evaluate_smooths_the_adapted_answers_when_asked(features, split, adapted):
    for bad in (dict(propagate_k=-1), dict(propagate_k=2.0), dict(adapt="self-pooled", propagate_k=3,
                                                                   propagate_alpha=1.0)):
        with pytest.raises(ConfigError, match=r"train\.propagate_"):
            TrainConfig(**bad)
    for mode in ("none", "online"):  # smoothing over a whole session is offline
        with pytest.raises(ConfigError, match="needs an offline adapt mode"):
            TrainConfig(adapt=mode, propagate_k=3, enhance=False)
    assert not {"propagate_k", "propagate_alpha"} & set(TrainConfig.for_method("ours", adapt="self-pooled").to_dict())
    assert TrainConfig.for_method("ours", adapt="self-pooled", propagate_k=5).to_dict()["propagate_k"] == 5
    res, sess = adapted
    idx = split[1]
    a = evaluate(res, features, idx, sessions=sess)["predictions"]
    b = evaluate(replace(res, config=replace(res.config, propagate_k=4)), features, idx, sessions=sess)["predictions"]
    ok = a["usable"]
    xs = centre_sessions(features.x[idx], sess[idx], ok)
    np.testing.assert_allclose(b["prob"][ok], propagate(a["prob"][ok], xs[ok], sess[idx][ok], k=4), atol=1e-5)
    assert (b["pred"] != a["pred"]).any()  # some answers change
