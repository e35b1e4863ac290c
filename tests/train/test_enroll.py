"""Enrolment of a new person (waveman.train.enroll, ``waveman enroll``): the recalibration, the
refusals, the personal bundle and the command."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

import synth
from waveman.cli import main
from waveman.features.featurize import extract_features
from waveman.io.dataset import Sample, write_dataset
from waveman.labels import GESTURES, NONE
from waveman.methods import method
from waveman.models.registry import create
from waveman.pipeline import Pipeline
from waveman.radar.pointcloud import PointCloud
from waveman.train.config import TrainConfig
from waveman.train.adapt import session_batchnorm
from waveman.train.enroll import ENROLL_L2, EnrolmentError, check_enrolment, enroll, fit_recalibration
from waveman.train.fit import fit

CLASSES = [*GESTURES, NONE]


# -- the recalibration --------------------------------------------------------------------------

def _answers(rng, per: int, k: int = 5):
    """Answers of a person whose class 0 the model takes for class 1 (class 0 second), the other
    classes well apart."""
    y = np.repeat(np.arange(k), per)
    logit = 5.0 * np.eye(k)[y]
    logit[y == 0] = [3.0, 5.0] + [0.0] * (k - 2)
    logit += rng.normal(0, 0.5, logit.shape)
    p = np.exp(logit)
    return p / p.sum(1, keepdims=True), y


def _apply(prob, w, b):
    return (np.log(np.clip(prob, 1e-6, None)) @ w.T + b).argmax(1)


def test_recalibration_undoes_a_confusion_of_the_person_on_other_rows():
    rng = np.random.default_rng(0)
    enrol, y = _answers(rng, 3)
    held, yh = _answers(rng, 100)
    assert (held[yh == 0].argmax(1) == 1).mean() > 0.95  # the model alone: class 0 answered as 1
    w, b = fit_recalibration(enrol, y)
    pred = _apply(held, w, b)
    assert (pred[yh == 0] == 0).mean() > 0.9
    for c in range(1, 5):  # the well-separated answers stay right
        assert (pred[yh == c] == c).mean() > 0.97, c


def test_recalibration_starts_at_and_shrinks_to_the_identity():
    rng = np.random.default_rng(1)
    enrol, y = _answers(rng, 3)
    w, b = fit_recalibration(enrol, y, l2=1e6)
    np.testing.assert_allclose(w, np.eye(5), atol=1e-4)
    np.testing.assert_allclose(b, 0.0, atol=1e-4)
    w, b = fit_recalibration(np.zeros((0, 5)), np.zeros(0, int))
    assert np.array_equal(w, np.eye(5)) and np.array_equal(b, np.zeros(5))


def test_a_class_without_rows_keeps_its_identity_row():
    rng = np.random.default_rng(2)
    enrol, y = _answers(rng, 3, k=6)
    keep = y != 5  # the reject class: no enrolment row
    w, b = fit_recalibration(enrol[keep], y[keep], ENROLL_L2)
    assert np.array_equal(w[5], np.eye(6)[5]) and b[5] == 0.0
    assert np.abs(w[:5] - np.eye(6)[:5]).max() > 0.05  # the others did move


def test_recalibration_refuses_bad_arrays():
    with pytest.raises(ValueError, match=r"prob \(N, K\) and y \(N,\)"):
        fit_recalibration(np.ones((3, 2)) / 2, np.zeros(2, int))
    with pytest.raises(ValueError, match=r"class indices in \[0, 2\)"):
        fit_recalibration(np.ones((3, 2)) / 2, np.array([0, 1, 2]))
    with pytest.raises(ValueError, match="not all finite"):
        fit_recalibration(np.full((2, 2), np.nan), np.array([0, 1]))


# -- the refusals -------------------------------------------------------------------------------

def test_check_enrolment_returns_the_person():
    labels = [g for g in GESTURES for _ in range(3)] + [NONE, NONE]
    assert check_enrolment(labels, ["U9"] * len(labels), CLASSES, 3) == "U9"
    assert check_enrolment(labels, ["U9"] * len(labels), CLASSES, 3, user="U9") == "U9"
    assert check_enrolment(labels, None, CLASSES, 3, user="me") == "me"
    assert check_enrolment(labels, None, CLASSES, 3) is None


@pytest.mark.parametrize("labels, participants, user, message", [
    ([g for g in GESTURES for _ in range(3)] + ["clap"], None, None,
     r"gesture\(s\) clap unknown to the bundle \(it knows wave, beckon, push, swipe_left, swipe_right\)"),
    ([g for g in GESTURES[1:] for _ in range(3)] + ["wave", "wave", "push"], None, None,
     r"fewer than 3 repetitions of 1 gesture\(s\): wave 2$"),
    ([g for g in GESTURES[:3] for _ in range(3)] + [NONE] * 9, None, None,
     r"fewer than 3 repetitions of 2 gesture\(s\): swipe_left 0, swipe_right 0"),
    ([g for g in GESTURES for _ in range(3)], ["A", "B", "C"] * 5, None,
     r"rows of 3 participants \(A, B, C\)"),
    ([g for g in GESTURES for _ in range(3)], ["A"] * 15, "B", r"the rows are of participant A, not of B"),
])
def test_check_enrolment_names_what_is_missing(labels, participants, user, message):
    with pytest.raises(EnrolmentError, match=message):
        check_enrolment(labels, participants, CLASSES, 3, user=user)


def test_check_enrolment_names_every_problem_at_once():
    labels = ["wave"] * 3 + ["clap"]
    with pytest.raises(EnrolmentError) as err:
        check_enrolment(labels, ["A", "B", "A", "A"], CLASSES, 3)
    text = str(err.value)
    assert "rows of 2 participants (A, B)" in text and "clap unknown" in text and "beckon 0" in text
    assert "wave" not in text.split("repetitions of")[1]  # wave has its 3
    with pytest.raises(EnrolmentError, match="min_reps: must be an integer >= 1"):
        check_enrolment(labels, None, CLASSES, 0)


# -- enrol into a small trained bundle ----------------------------------------------------------

@pytest.fixture(scope="module")
def adaptive(tmp_path_factory):
    """A quickly trained bundle of session-referenced inputs (train.adapt="online"), saved."""
    path = synth.write(tmp_path_factory.mktemp("enrol") / "train.h5", per_cell=6, positions=("P1", "P3", "P5"),
                       reject=3, seed=0)
    fs = extract_features(path, method("baseline").spec(), progress=False)
    cfg = TrainConfig.for_method("baseline", epochs=20, adapt="online")
    res = fit(fs, np.arange(len(fs.labels)), train_config=cfg, sessions=np.asarray(fs.meta["position"]).astype(str),
              progress=False, num_threads=1)
    pipe = res.pipeline()
    assert pipe.adaptive
    return pipe, pipe.save(path.parent / "base.wvm")


def _person(n: int = 3, where: str = "P4", seed: int = 7):
    rng = np.random.default_rng(seed)
    d, az, el = synth.POSITIONS[where]
    labels = [g for g in GESTURES for _ in range(n)]
    return [synth.instance(g, d, az, el, rng) for g in labels], labels


def test_enroll_recalibrates_the_session_referenced_answers(adaptive, tmp_path):
    base, _ = adaptive
    inst, labels = _person()
    personal = enroll(base, inst, labels, user="U900")
    cal = personal.calibration
    assert cal["user"] == "U900" and cal["repetitions"] == {g: 3 for g in GESTURES} and cal["l2"] == ENROLL_L2
    assert cal["weight"].shape == (6, 6) and cal["bias"].shape == (6,)
    assert np.array_equal(cal["weight"][5], np.eye(6)[5]) and cal["bias"][5] == 0.0  # "none": no rows
    # the answers it was fitted on: one session of all the instances, with its BatchNorm statistics
    x = np.stack([base.featurize(f).x for f in inst])
    s = base.new_session(10.0, capacity=len(x))
    y = np.array([base.classes.index(g) for g in labels])
    for row, label in zip(x, y):  # each counted as the gesture it is (its class template)
        s.add(row, int(label))
    x = s.prepare(x)
    prob = base.probabilities(x, model=session_batchnorm(base.model, x, 10.0))
    y = np.array([base.classes.index(g) for g in labels])
    w, b = fit_recalibration(prob, y)
    np.testing.assert_allclose(cal["weight"], w, atol=1e-6)
    ce = [float(-np.log(q[np.arange(len(y)), y]).mean()) for q in (prob, personal.recalibrate(prob))]
    assert ce[1] < ce[0] - 0.05, ce
    e = personal.metadata["enrolment"]
    assert e["user"] == "U900" and e["unusable"] == 0 and e["prior_rows"] == 10.0
    assert e["accuracy_before"] == pytest.approx(np.mean(prob.argmax(1) == y))
    assert personal.metadata["train"] == base.metadata["train"] and personal.session_prior is not None
    assert base.calibration is None and "enrolment" not in base.metadata  # the bundle given is untouched

    back = Pipeline.load(personal.save(tmp_path / "me.wvm"))
    assert back.calibration["user"] == "U900" and back.calibration["repetitions"] == cal["repetitions"]
    np.testing.assert_allclose(back.calibration["weight"], cal["weight"])
    # the person's session mean (which sessions are theirs), counted with the true classes
    np.testing.assert_allclose(back.calibration["session_mean"], cal["session_mean"])
    assert cal["session_mean"].shape == tuple(base.spec.shape)
    np.testing.assert_allclose(back.probabilities(x, model=session_batchnorm(back.model, x, 10.0)),
                               personal.recalibrate(prob), atol=1e-5)
    assert back.metadata["enrolment"]["accuracy_after"] == e["accuracy_after"]
    # enrolling a personal bundle again replaces its calibration (fitted on the raw answers)
    again = enroll(back, inst, labels, user="U901")
    np.testing.assert_allclose(again.calibration["weight"], cal["weight"], atol=1e-5)
    assert again.calibration["user"] == "U901"


def test_enroll_drops_unusable_instances_and_counts_them(adaptive):
    base, _ = adaptive
    inst, labels = _person(n=4)
    bad = [PointCloud.empty(i) for i in range(12)]
    personal = enroll(base, [*inst, bad, []], [*labels, "wave", "push"], user="U900")
    assert personal.metadata["enrolment"]["unusable"] == 2
    assert personal.calibration["repetitions"] == {g: 4 for g in GESTURES}
    inst[0] = inst[1] = bad  # two of wave's four: two left
    with pytest.raises(EnrolmentError, match=r"2 of 20 enrolment instances were unusable \(.*\); .*wave 2"):
        enroll(base, inst, labels, user="U900")


def test_enroll_into_a_bundle_of_absolute_inputs():
    spec = method("baseline").spec()
    cfg = TrainConfig.for_method("baseline")
    kw = cfg.model_options(len(CLASSES), spec.shape)
    torch.manual_seed(0)
    base = Pipeline(spec, create(cfg.model, **kw), CLASSES, model_name=cfg.model, model_kwargs=kw)
    inst, labels = _person()
    personal = enroll(base, inst, labels, user="U1")
    prob = base.probabilities(np.stack([base.featurize(f).x for f in inst]))
    w, _ = fit_recalibration(prob, np.array([CLASSES.index(g) for g in labels]))
    np.testing.assert_allclose(personal.calibration["weight"], w, atol=1e-6)
    assert personal.metadata["enrolment"]["prior_rows"] is None
    with pytest.raises(EnrolmentError, match="15 instances for 14 labels"):
        enroll(base, inst, labels[:-1], user="U1")


# -- the command --------------------------------------------------------------------------------

def _dataset(path, participants=None, labels=None, n=3, reject=2):
    inst, lab = _person(n=n)
    lab = labels if labels is not None else lab
    who = participants if participants is not None else ["U900"] * len(lab)
    rows = [Sample(f, {"participant": p, "label": g, "kind": "gesture", "position": "sofa"})
            for f, g, p in zip(inst, lab, who)]
    rng = np.random.default_rng(3)
    rows += [Sample(synth.instance("none", 3.2, -30.0, -6.0, rng), {"participant": who[0], "label": NONE,
                                                                     "kind": "reject", "position": "sofa"})
             for _ in range(reject)]
    return write_dataset(path, rows, radar_config={})


def test_enroll_command_writes_a_personal_bundle(adaptive, tmp_path, capsys):
    _, bundle = adaptive
    data = _dataset(tmp_path / "me.h5")
    out = tmp_path / "me.wvm"
    assert main(["enroll", "--model", str(bundle), "--data", str(data), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and "enrolled U900 (15 repetitions: wave 3, beckon 3" in lines[0]
    assert "accuracy on the enrolment rows" in lines[0] and "->" in lines[0]
    assert Pipeline.load(out).calibration["user"] == "U900"
    assert main(["enroll", "--model", str(bundle), "--data", str(data), "--out", str(out)]) == 2
    assert "exists; --force replaces it" in capsys.readouterr().err
    assert main(["enroll", "--model", str(bundle), "--data", str(data), "--out", str(out), "--force",
                 "--min-reps", "2"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["me.h5", "me.wvm"]


@pytest.mark.parametrize("case, message", [
    ("unknown", "clap unknown to the bundle"),
    ("few", r"fewer than 3 repetitions of 1 gesture\(s\): swipe_right 2"),
    ("two", r"rows of 2 participants \(U900, U901\)"),
    ("user", "the rows are of participant U900, not of U7"),
    ("missing", "no such dataset file"),
    ("no-bundle", "no such"),
])
def test_enroll_command_refuses_bad_input_in_one_line(adaptive, tmp_path, capsys, case, message):
    _, bundle = adaptive
    labels = [g for g in GESTURES for _ in range(3)]
    args = []
    if case == "unknown":
        data = _dataset(tmp_path / "p.h5", labels=labels[:-1] + ["clap"])
    elif case == "few":
        data = _dataset(tmp_path / "p.h5", labels=labels[:-1] + ["wave"])
    elif case == "two":
        data = _dataset(tmp_path / "p.h5", participants=["U900", "U901"] * 7 + ["U900"])
    elif case == "user":
        data, args = _dataset(tmp_path / "p.h5"), ["--user", "U7"]
    elif case == "missing":
        data = tmp_path / "nothing.h5"
    else:
        data, bundle = _dataset(tmp_path / "p.h5"), tmp_path / "nothing.wvm"
    before = sorted(p.name for p in tmp_path.iterdir())
    rc = main(["enroll", "--model", str(bundle), "--data", str(data), "--out", str(tmp_path / "me.wvm"), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("waveman enroll: error: "), err
    assert re.search(message, err[0]), err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no bundle, no temporary file
