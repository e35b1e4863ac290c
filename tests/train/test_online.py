"""Session statistics kept causally: training with ``adapt="online"``, the bundle's session prior,
:class:`waveman.features.session.RunningSession` and the runtime's :class:`OnlineAdapter`."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from waveman.features.featurize import Featurized
from waveman.features.session import RunningSession, reference_snr, snr_shift
from waveman.features.align import UserPosition
from waveman.labels import NONE
from waveman.pipeline import Pipeline
from waveman.runtime.adapt import AdaptConfig, OnlineAdapter
from waveman.train.adapt import ONLINE_ANCHORS, session_batchnorm
from waveman.train.config import TrainConfig
from waveman.train.fit import fit


def test_a_running_session_starts_from_the_prior_and_weighs_what_it_saw():
    rng = np.random.default_rng(0)
    m0 = rng.random((2, 4, 5)).astype(np.float32)
    s = RunningSession(m0, None, None, prior_rows=10, capacity=40)
    x = rng.random((2, 4, 5)).astype(np.float32)
    np.testing.assert_allclose(s.prepare(x), x - m0, atol=1e-6)  # nothing seen: the training mean
    rows = rng.random((30, 2, 4, 5)).astype(np.float32) + 2.0
    for r in rows:
        s.add(r)
    want = (10 * m0 + rows.sum(0)) / 40
    np.testing.assert_allclose(s.mean(0), want, atol=1e-5)
    # a decision counts its own input but does not remember it
    np.testing.assert_allclose(s.prepare(x, include=True), x - (10 * m0 + rows.sum(0) + x) / 41, atol=1e-5)
    assert len(s) == 30
    for r in rows:  # bounded: only the last 40 inputs are kept
        s.add(r + 1.0)
    assert len(s) == 40
    kept = np.concatenate([rows[-10:], rows + 1.0])
    np.testing.assert_allclose(s.mean(0), (10 * m0 + kept.sum(0)) / 50, atol=1e-5)
    with pytest.raises(ValueError, match="shape"):
        s.add(np.zeros((3, 4, 5), np.float32))


def test_class_templates_make_the_session_mean_blind_to_the_gesture_mix():
    """A person repeating one gesture: counted as its template plus the session's offset, the inputs
    estimate the offset, not the gesture (without templates the gesture itself is taken out)."""
    rng = np.random.default_rng(4)
    templates = rng.normal(0, 1, (3, 2, 4, 5)).astype(np.float32)
    templates -= templates.mean(0)
    offset = rng.normal(0, 1, (2, 4, 5)).astype(np.float32)
    m0 = np.zeros((2, 4, 5), np.float32)
    with_t = RunningSession(m0, None, None, prior_rows=1, capacity=64, class_means=templates)
    without = RunningSession(m0, None, None, prior_rows=1, capacity=64)
    for _ in range(40):  # only gesture 2
        with_t.add(templates[2] + offset, label=2)
        without.add(templates[2] + offset)
    np.testing.assert_allclose(with_t.mean(0), 40 / 41 * offset, atol=1e-5)
    np.testing.assert_allclose(with_t.prepare(templates[2] + offset), templates[2] + offset / 41, atol=1e-5)
    assert np.abs(without.prepare(templates[2] + offset)).max() < 0.1 * np.abs(templates[2]).max()
    with pytest.raises(ValueError, match="class means"):
        RunningSession(m0, None, None, 1, 8, class_means=np.zeros((3, 2, 4, 6), np.float32))


def _st_rows(peak: int, n: int, rng) -> np.ndarray:
    """(n, 1, 32, 8) ST spectrograms whose SNR sits around bin ``peak``."""
    x = np.zeros((n, 1, 32, 8), np.float32)
    for i in range(n):
        for t in range(8):
            x[i, 0, np.clip(peak + rng.integers(-2, 3), 0, 31), t] = 1.0
    return x


def test_the_running_snr_reference_tends_to_the_whole_sessions():
    rng = np.random.default_rng(1)
    prior = _st_rows(16, 50, rng)[:, 0].sum(axis=2).mean(0)  # a training set centred already
    bright = _st_rows(23, 80, rng)
    offline = reference_snr(bright, np.array(["s"] * 80, object), channel=0)[1]["s"]
    assert offline <= -6  # a session 7 bins brighter is moved down
    s = RunningSession(np.zeros((1, 32, 8), np.float32), prior, 0, prior_rows=10, capacity=64)
    assert s.shift() == snr_shift(prior)  # nothing seen: the prior's level
    shifts = []
    for r in bright:
        s.add(r)
        shifts.append(s.shift())
    assert abs(shifts[-1] - offline) <= 1
    assert abs(shifts[0]) < abs(shifts[-1])  # one input moves it only part of the way
    ref = s.prepare(bright[0]) + s.mean(s.shift())  # the referenced input, before centring
    assert abs(int(np.argmax(ref[0].sum(1))) - (int(np.argmax(bright[0, 0].sum(1))) + s.shift())) <= 0


@pytest.fixture(scope="module")
def online(features, split):
    """A model trained on session-centred inputs, whose bundle carries the training statistics."""
    cfg = TrainConfig.for_method("alignment", epochs=10, adapt="online")
    sess = np.asarray(features.meta["position"]).astype(str)
    res = fit(features, split[0], train_config=cfg, sessions=sess, progress=False, num_threads=1)
    return res, sess


def test_an_online_model_makes_a_bundle_with_its_session_prior(online, features, split, tmp_path):
    res, _ = online
    pipe = res.pipeline()
    assert pipe.adaptive
    rows = split[0][features.usable[split[0]]]
    np.testing.assert_allclose(pipe.session_prior["mean_input"], features.x[res.train_idx].mean(0), atol=1e-5)
    cm = pipe.session_prior["class_means"]  # the classes' session-centred means: they sum to about zero
    assert cm.shape == (len(pipe.classes), *features.x.shape[1:])
    assert np.abs(cm.mean(0)).max() < 0.5 * np.abs(cm).max()
    ax, ay = pipe.session_prior["anchor_inputs"], pipe.session_prior["anchor_labels"]
    assert ax.dtype == np.float16 and len(ax) == min(ONLINE_ANCHORS, len(res.train_idx)) == len(ay)
    labels = np.array([pipe.classes.index(str(v)) for v in features.labels[res.train_idx]])
    assert set(ay) == set(labels)  # every class the model learnt has anchors
    back = Pipeline.load(pipe.save(tmp_path / "m.wvm"))
    assert back.adaptive and back.session_prior["snr_histogram"] is None
    for k in ("mean_input", "class_means", "anchor_inputs", "anchor_labels"):
        np.testing.assert_array_equal(back.session_prior[k], pipe.session_prior[k])
    with pytest.raises(ValueError, match="anchors"):
        Pipeline(pipe.spec, pipe.model, pipe.classes,
                 session_prior={**pipe.session_prior, "anchor_labels": ay + len(pipe.classes)})
    # served without adaptation it answers with the training statistics: the model's own input
    x = features.x[rows[:20]] - pipe.session_prior["mean_input"]
    np.testing.assert_allclose(back.probabilities(x), pipe.probabilities(x), atol=1e-5)
    with pytest.raises(Exception, match="enhancer"):
        TrainConfig.for_method("ours", adapt="online")


def test_the_anchor_count_is_the_first_rows_of_one_draw_and_zero_keeps_none(features):
    """``waveman train --anchors N``: fewer anchors are the first rows of the same draw (a finished run
    given another count only re-draws them); 0 leaves them out, and the bundle adapts without
    self-training."""
    from waveman.train.fit import _session_prior

    rows = np.flatnonzero(features.usable)[:60]
    sess = np.asarray(features.meta["position"]).astype(str)
    y = np.arange(len(rows)) % 3
    many, few = (_session_prior(features, features.x, rows, sess, y, 3, seed=1, anchors=n) for n in (40, 25))
    assert len(many["anchor_inputs"]) == 40 and len(few["anchor_inputs"]) == 25
    assert {r.tobytes() for r in few["anchor_inputs"]} <= {r.tobytes() for r in many["anchor_inputs"]}
    none = _session_prior(features, features.x, rows, sess, y, 3, seed=1, anchors=0)
    assert "anchor_inputs" not in none and "anchor_labels" not in none
    np.testing.assert_array_equal(none["class_means"], many["class_means"])


class _Given:
    """A segment whose model input is already known (the adapter featurises through the pipeline)."""

    def __init__(self, x, user):
        self.x, self.user = x, user


def _served(pipe):
    """``pipe`` with featurisation replaced by reading :class:`_Given` inputs."""
    pipe = Pipeline(pipe.spec, pipe.model, pipe.classes, session_prior=pipe.session_prior)
    pipe.featurize = lambda g: Featurized(np.asarray(g.x, np.float32), True, "", g.user, 1.0)
    return pipe


def _user(x, y):
    return UserPosition(float(np.hypot(x, y)), 0.0, 0.0, x, y, 0.0)


def test_online_adaptation_takes_out_what_a_session_shares(online, features):
    """A session seen with a weaker gain and a pattern on every input is answered as it was without
    them once the adapter has seen it; the same inputs through the plain pipeline are not."""
    res, sess = online
    pipe = _served(res.pipeline())
    rows = np.flatnonzero((sess == "P2") & features.usable)
    pattern = np.random.default_rng(3).random(features.x.shape[1:]).astype(np.float32)
    moved = 0.3 * features.x[rows] + pattern
    here = _user(0.0, 2.0)

    config = AdaptConfig(prior_rows=1.0, capacity=len(rows), class_templates=False)
    a = [OnlineAdapter(pipe, config, synchronous=True) for _ in range(2)]
    for x, y in zip(features.x[rows], moved):  # the session is seen once, then answered
        a[0].predict(_Given(x, here))
        a[1].predict(_Given(y, here))
    pa = np.array([a[0].predict(_Given(x, here)).label for x in features.x[rows]])
    pb = np.array([a[1].predict(_Given(y, here)).label for y in moved])
    assert len(a[0].sessions) == 1 and a[0].sessions[0].model is not None  # AdaBN ran
    assert (pa == pb).mean() >= 0.9, (pa == pb).mean()
    plain_a = np.array([p.label for p in (pipe.answer(q, Featurized(x, True, "", here, 1.0)) for q, x in zip(
        pipe.probabilities(features.x[rows] - pipe.session_prior["mean_input"]), features.x[rows]))])
    plain_b = np.array([p.label for p in (pipe.answer(q, Featurized(x, True, "", here, 1.0)) for q, x in zip(
        pipe.probabilities(moved - pipe.session_prior["mean_input"]), moved))])
    assert (plain_a != plain_b).mean() > 0.3


def test_sessions_follow_the_users_place_and_are_bounded(online, features):
    res, _ = online
    pipe = _served(res.pipeline())
    x = features.x[np.flatnonzero(features.usable)[0]]
    ad = OnlineAdapter(pipe, AdaptConfig(radius_m=0.5, max_sessions=2, adabn=False), synchronous=True)
    ad.predict(_Given(x, _user(0.0, 1.5)))
    ad.predict(_Given(x, _user(0.2, 1.6)))  # 0.22 m away: the same person at the same place
    assert len(ad.sessions) == 1
    ad.predict(_Given(x, _user(1.5, 1.5)))
    assert len(ad.sessions) == 2
    ad.predict(_Given(x, _user(-1.5, 3.0)))  # a third place: the session unused longest is forgotten
    assert len(ad.sessions) == 2 and 0 not in ad.sessions


def test_unusable_segments_do_not_enter_a_session(online, features):
    res, _ = online
    pipe = _served(res.pipeline())
    x = features.x[np.flatnonzero(features.usable)[0]]
    ad = OnlineAdapter(pipe, AdaptConfig(), synchronous=True)
    ad.predict(_Given(x, _user(0.0, 2.0)))
    pipe.featurize = lambda g: Featurized(np.zeros_like(x), False, "2 frames, need at least 4", g.user, 0.0)
    p = ad.predict(_Given(x, _user(0.0, 2.0)))
    assert p.label == NONE and not p.usable and "frames" in p.reason
    assert [len(s.stats) for s in ad.sessions.values()] == [1]


def test_adabn_runs_off_the_decision_path(online, features):
    res, _ = online
    pipe = _served(res.pipeline())
    rows = np.flatnonzero(features.usable)[:12]
    ad = OnlineAdapter(pipe, AdaptConfig(adabn_min_rows=2, prior_rows=1.0))
    for r in rows:
        ad.predict(_Given(features.x[r], _user(0.0, 2.0)))
    ad.wait()
    s = next(iter(ad.sessions.values()))
    assert s.model is not None and s.model is not pipe.model
    want = session_batchnorm(pipe.model, s.stats.prepared_inputs(), 1.0)
    for (k, v), w in zip(s.model.state_dict().items(), want.state_dict().values()):
        if "running" in k:
            np.testing.assert_allclose(v.numpy(), w.numpy(), rtol=1e-5, atol=1e-6)
    ad.close()


def _answers(pipe, model, x):
    return pipe.probabilities(x, model=model, calibrate=False).argmax(1)


def test_self_training_fits_a_new_session_off_the_path_and_keeps_the_anchors(online, features, split):
    """Every ``self_train_every`` usable segments a copy of the model is fine-tuned on the sessions'
    confident answers and the bundle's anchors: the sessions' AdaBN copies are then made from it, it
    still answers the anchors (no drift) and it follows the new session at least as well as AdaBN
    on the trained model."""
    res, sess = online
    pipe = _served(res.pipeline())
    rows = split[1][features.usable[split[1]]]  # positions the model never trained on
    rows = np.random.default_rng(0).permutation(rows)[:48]
    gain = 0.6 * features.x[rows] + 0.05  # a weaker link and a floor: what centring and AdaBN are for
    ad = OnlineAdapter(pipe, AdaptConfig(self_train_every=24, self_train_pool=48, prior_rows=1.0),
                       synchronous=True)
    assert ad.self_training and ad.base is pipe.model
    for i, x in enumerate(gain):
        ad.predict(_Given(x, _user(0.0, 2.0)))
        assert ad.self_trained == (i + 1) // 24
    s = next(iter(ad.sessions.values()))
    assert ad.base is not pipe.model and s.model is not None
    want = session_batchnorm(ad.base, s.stats.prepared_inputs(), 1.0)  # the session's copy: AdaBN of the tuned one
    for (k, v), w in zip(s.model.state_dict().items(), want.state_dict().values()):
        np.testing.assert_allclose(v.numpy(), w.numpy(), rtol=1e-5, atol=1e-6)
    ax = pipe.session_prior["anchor_inputs"].astype(np.float32)
    ay = pipe.session_prior["anchor_labels"]
    before, after = ((_answers(pipe, m, ax) == ay).mean() for m in (pipe.model, ad.base))
    assert after >= before - 0.05, (before, after)
    y = np.array([pipe.classes.index(str(v)) for v in features.labels[rows]])
    x = s.stats.prepared_inputs()
    adabn = (_answers(pipe, session_batchnorm(pipe.model, x, 1.0), x) == y[-len(x):]).mean()
    tuned = (_answers(pipe, s.model, x) == y[-len(x):]).mean()
    assert tuned >= adabn - 0.05, (adabn, tuned)
    assert len(ad.memory) <= 48
    # a bundle without anchors (made before them) adapts without self-training
    old = Pipeline(pipe.spec, pipe.model, pipe.classes,
                   session_prior={k: v for k, v in pipe.session_prior.items() if not k.startswith("anchor")})
    assert not OnlineAdapter(old).self_training
    assert not OnlineAdapter(pipe, AdaptConfig(self_train_every=0)).self_training
    with pytest.raises(Exception, match="self_train_every"):
        AdaptConfig(self_train_every=-1)


def test_self_training_runs_on_the_worker_thread(online, features):
    res, _ = online
    pipe = _served(res.pipeline())
    rows = np.flatnonzero(features.usable)[:16]
    ad = OnlineAdapter(pipe, AdaptConfig(self_train_every=8, adabn_min_rows=2, prior_rows=1.0))
    for r in rows:
        ad.predict(_Given(features.x[r], _user(0.0, 2.0)))
    ad.wait()
    assert ad.self_trained == 2 and ad.base is not pipe.model
    assert ad._worker is not None and ad._worker.is_alive()
    ad.close()


def test_online_adaptation_refuses_a_model_of_absolute_inputs(trained):
    with pytest.raises(ValueError, match="absolute inputs"):
        OnlineAdapter(trained.pipeline())
    with pytest.raises(ValueError, match="session statistics"):
        trained.pipeline().new_session(10, 8)
    with pytest.raises(Exception, match="radius_m"):
        AdaptConfig(radius_m=0)
    with pytest.raises(Exception, match="capacity"):
        AdaptConfig(capacity=0)
    assert replace(AdaptConfig(), adabn=False).adabn is False


def test_a_personal_recalibration_applies_in_the_persons_sessions_only(online, features):
    """A personal bundle's recalibration (waveman enroll) answers the sessions that look like the
    enrolled person's; other people's sessions get the base answers."""
    res, _ = online
    base = _served(res.pipeline())
    k = len(base.classes)
    swap = np.eye(k)[np.roll(np.arange(k), 1)] * 30.0  # answer every class as the next one
    rows = np.flatnonzero(features.usable)[:30]
    offset = 2.0 * np.abs(np.random.default_rng(6).normal(0, 1, features.x.shape[1:])).astype(np.float32)
    person = base.new_session(10.0, 64)
    for r in rows:
        person.add(features.x[r] + offset)
    personal = Pipeline(base.spec, base.model, base.classes, session_prior=base.session_prior,
                        calibration={"weight": swap, "bias": np.zeros(k), "user": "U1",
                                     "session_mean": person.current_mean()})
    personal.featurize = base.featurize
    config = AdaptConfig(adabn=False, class_templates=False)  # the same statistics for both, answers aside
    plain = OnlineAdapter(base, config, synchronous=True)
    mine = OnlineAdapter(personal, config, synchronous=True)
    here, there = _user(0.0, 2.0), _user(2.0, 2.0)
    same_person, other = [], []
    for r in rows:
        same_person.append((mine.predict(_Given(features.x[r] + offset, here)),
                            plain.predict(_Given(features.x[r] + offset, here))))
        other.append((mine.predict(_Given(features.x[r], there)), plain.predict(_Given(features.x[r], there))))
    shifted = [base.classes[(base.classes.index(b.label) + 1) % k] for _, b in same_person[10:]]
    assert [a.label for a, _ in same_person[10:]] == shifted  # the person: recalibrated
    assert [a.label for a, _ in other] == [b.label for _, b in other]  # someone else: the base answers


def test_a_compiled_session_copy_answers_as_the_torch_one(online, features):
    """serve runs a session's AdaBN copy on onnxruntime, compiled off the decision path."""
    res, _ = online
    pipe = res.pipeline()
    onnx = Pipeline(pipe.spec, pipe.model, pipe.classes, session_prior=pipe.session_prior, backend="onnx")
    x = features.x[np.flatnonzero(features.usable)[:16]] - pipe.session_prior["mean_input"]
    m = session_batchnorm(pipe.model, x, 1.0)
    run = onnx.compile(m)
    assert not isinstance(run, type(m))
    np.testing.assert_allclose(onnx.probabilities(x, model=run), pipe.probabilities(x, model=m), atol=1e-4)
    assert pipe.compile(m) is m  # a torch pipeline runs the copy itself


def _garbage_stream(minutes: float, period_s: float, seed: int = 0):
    """(frame, None) items: ``minutes`` of a person who never gestures (a hand wandering at random, as
    the reject motions do) between stretches of scattered noise points and of nothing."""
    import sys
    from pathlib import Path as P

    sys.path.insert(0, str(P(__file__).parent))
    import synth
    from waveman.radar.pointcloud import PointCloud

    rng = np.random.default_rng(seed)
    n_total, k = int(minutes * 60 / period_s), 0
    while k < n_total:
        kind = rng.integers(3)
        if kind == 0:  # daily motion: a wandering hand somewhere in the room
            d, az, el = synth.POSITIONS[rng.choice(list(synth.POSITIONS))]
            frames = synth.instance("none", d, az, el, rng)
        elif kind == 1:  # noise: a few points anywhere, any velocity
            frames = []
            for _ in range(int(rng.integers(10, 60))):
                n = int(rng.integers(1, 12))
                xyz = rng.uniform([-3, 0.5, -1], [3, 6, 1.5], (n, 3))
                frames.append(PointCloud.from_xyz(xyz[:, 0], xyz[:, 1], xyz[:, 2], rng.normal(0, 1.5, n),
                                                  rng.uniform(0.1, 1, n), snr=rng.uniform(5, 30, n)))
        else:  # nothing
            frames = [PointCloud.from_xyz(*np.zeros((5, 0)))] * int(rng.integers(10, 40))
        for f in frames:
            yield PointCloud.from_xyz(f.x, f.y, f.z, f.velocity, f.amplitude, snr=f.snr, frame_index=k,
                                      timestamp=k * period_s), None
            k += 1


def test_ten_minutes_of_garbage_do_not_drift_into_false_commands(online):
    """Adapting on daily motion and noise (nobody gestures) sends no more commands than the plain
    bundle, and no more late in the stream than early; the memory stays bounded."""
    from waveman.runtime.serve import DecisionConfig, Recogniser, run

    res, _ = online
    pipe = res.pipeline()
    period = 0.05
    sent = {}
    for mode in ("none", "online"):
        adapter = OnlineAdapter(pipe, AdaptConfig(), synchronous=True) if mode == "online" else None
        rec = Recogniser(pipe, period, None, DecisionConfig(), adapter)
        out = run(_garbage_stream(10.0, period), rec, None, heartbeat_s=None)
        t = np.array([d.segment.detected_s for d in out.decisions if d.sent])
        sent[mode] = (len(t), int((t < 300).sum()), int((t >= 300).sum()), len(out.decisions))
        if adapter is not None:
            assert len(adapter.sessions) <= adapter.config.max_sessions
            assert all(len(s.stats) <= adapter.config.capacity for s in adapter.sessions.values())
            assert any(s.model is not None for s in adapter.sessions.values())  # it did adapt
    (n0, _, _, segs), (n1, early, late, _) = sent["none"], sent["online"]
    assert segs > 50, sent  # the stream gave the recogniser plenty to answer
    assert n1 <= n0 + max(3, 0.1 * n0), sent
    assert late <= early + max(3, 0.25 * early), sent
