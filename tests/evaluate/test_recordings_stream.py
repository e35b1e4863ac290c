"""``waveman evaluate recordings --mode stream``: recordings streamed through the runtime, sent commands scored."""

from __future__ import annotations

import csv
import gzip
import json
import shutil
import socket
from pathlib import Path

import pytest

import waveman
import waveman.evaluate.recording_streams as rs
import waveman.runtime.cli as rcli
from waveman.cli import main
from waveman.evaluate.recording_streams import Span, evaluate_recording_streams, score_file, stream_recording
from waveman.io import mhomeges
from waveman.io.mhomeges import load_samples
from waveman.pipeline import Pipeline, Prediction
from waveman.runtime.segment import SegmentConfig
from waveman.runtime.serve import DecisionConfig, Recogniser

FIXTURES = Path(__file__).parents[1] / "fixtures" / "mhomeges"
BUNDLE = Path(waveman.__file__).parent / "assets" / "default.wvm"
PUSH = FIXTURES / "longGes_1.2m" / "806" / "point_806_1.2m_push.csv.gz"
DOWN = FIXTURES / "longGes_3m" / "810" / "point_810_3m_down.csv.gz"
PERIOD_S = mhomeges.FRAME_PERIOD_S

#: Synthetic gesture file: three repetitions, a 4-frame blip (under split_repetitions' 5 frames: no
#: repetition, so idle time) and the last segment (the volunteer stopping the recording); every gap
#: is >= 10 missing frames (a cut) and < 50 (restored whole by the mhomeges: source). The third
#: repetition holds still for 3 frames after 1.5 s of motion: serve's mhomeges segmentation bridges
#: that (0.45 s hold), the default one (0.25 s) would cut it in two.
REPS = [(0, 14), (40, 54), (100, 122)]
MOVING = [(0, 14), (40, 54), (100, 114), (118, 122)]
BLIP = (70, 73)
LAST = (140, 169)
#: Synthetic daily file: 600 frames (1 minute), one static point each, three moving bursts.
DAILY_FRAMES = 600
DAILY_BURSTS = [(100, 114), (300, 314), (500, 514)]


def _write_csv(path: Path, moving: list[tuple[int, int]], static_frames: range | None = None) -> None:
    """An mHomeGes CSV: 6 points moving at 0.8 m/s at 1.5 m in each ``moving`` frame range (inclusive),
    one static point in the other ``static_frames``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = ["Frame #,# Obj,X,Y,Z,Doppler,Intensity"]
    active = {f for a, b in moving for f in range(a, b + 1)}
    for f in sorted(active | set(static_frames or ())):
        if f in active:
            rows += [f"{f},6,{0.05 * k - 0.15:.3f},1.5,0.1,0.8,300" for k in range(6)]
        else:
            rows.append(f"{f},1,0.2,2.0,0.0,0.0,300")
    with gzip.open(path, "wt", encoding="utf-8") as fh:
        fh.write("\n".join(rows) + "\n")


def _push_everything(monkeypatch) -> None:
    """Serve the bundle asked for (its labels and frame period) with a classifier that answers push, 0.9."""
    def fake(model, threads=1, backend="onnx"):
        p = Pipeline.load(model)
        p.predict = lambda frames: Prediction("push", 0.9)
        return p

    monkeypatch.setattr(rs, "load_pipeline", fake)


@pytest.fixture()
def synthetic(tmp_path) -> Path:
    root = tmp_path / "synthetic"
    _write_csv(root / "longGes_1.2m" / "806" / "point_806_1.2m_push.csv.gz", [*MOVING, BLIP, LAST])
    _write_csv(root / "dailyRandom" / "point_806_tiny.csv.gz", DAILY_BURSTS, range(DAILY_FRAMES))
    return root


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# -- the scoring rules ----------------------------------------------------------------------------------
def test_scoring_rules_on_a_hand_made_decision_list():
    reps = [Span(0, 10, 20, 11), Span(1, 40, 50, 11), Span(2, 70, 80, 11), Span(3, 100, 110, 11)]
    last = Span(4, 140, 170, 31)
    sent = [(8, 12, "push"),            # overlaps rep 0 by its last frames: right
            (45, 46, "wave"),           # rep 1: wrong
            (99, 101, "push"), (109, 115, "push"),  # rep 3: two decisions, multiple
            (25, 35, "push"),           # between repetitions: a false command
            (150, 160, "push"),         # only in the last segment: ignored
            (171, 180, "push")]         # after the last segment: a false command
    sc = score_file(reps, last, sent, "push", known={"push", "wave"})
    assert sc.outcomes == ["correct", "wrong", "missed", "multiple"]
    assert sc.answers == [["push"], ["wave"], [], ["push", "push"]]
    assert (sc.false_commands, sc.ignored_last, sc.on_unknown) == (2, 1, 0)
    assert sc.verdicts == ["rep 0", "rep 1", "rep 3", "rep 3", "false command", "last segment", "false command"]
    # touching frames count as overlap (closed intervals); one frame short does not
    assert score_file([Span(0, 10, 20, 11)], None, [(20, 25, "push")], "push", {"push"}).outcomes == ["correct"]
    assert score_file([Span(0, 10, 20, 11)], None, [(21, 25, "push")], "push", {"push"}).false_commands == 1
    # a gesture the bundle does not know: not scored, its commands counted apart, not false
    sc = score_file(reps, last, sent, "down", known={"push", "wave"})
    assert sc.outcomes == [None] * 4 and sc.on_unknown == 4 and sc.false_commands == 2
    # a daily-motion file: every sent decision is a false command, the last segment included
    sc = score_file(reps, last, sent, "dailyRandom", known={"push"}, daily=True)
    assert sc.false_commands == len(sent) and sc.outcomes == [] and sc.ignored_last == 0


# -- a real fixture file, as instances mode and as serve see it ------------------------------------------
def _serve_recogniser(pipeline):
    def new(frame_period_s):
        return Recogniser(pipeline, frame_period_s, SegmentConfig.preset("mhomeges"), DecisionConfig())
    return new


@pytest.mark.parametrize("path", [PUSH, DOWN])
def test_stream_has_the_repetitions_of_instances_mode(path, tmp_path):
    root = tmp_path / "one"
    dest = root / path.parent.parent.name / path.parent.name / path.name
    dest.parent.mkdir(parents=True)
    shutil.copyfile(path, dest)
    samples = load_samples(root, progress=False)
    rec = mhomeges.scan(root)[0]
    fs = stream_recording(rec, _serve_recogniser(Pipeline.load(BUNDLE)))
    assert len(fs.repetitions) == len(samples) == 2
    for span, s in zip(fs.repetitions, samples):
        assert (span.first_frame, span.last_frame) == (s.frames[0].frame_index, s.frames[-1].frame_index)
        assert span.frames == len(s.frames)
    all_reps = mhomeges.split_repetitions(mhomeges.read_recording(path))
    assert (fs.last.first_frame, fs.last.last_frame) == (all_reps[-1][0].frame_index, all_reps[-1][-1].frame_index)
    # every frame from the first recorded to the last is streamed (no gap here reaches the source's cap)
    assert fs.frames == all_reps[-1][-1].frame_index - all_reps[0][0].frame_index + 1
    assert fs.idle_frames == fs.frames - sum(len(r) for r in all_reps)


def _serve_print(path: Path, capsys) -> list[dict]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:  # absorbs serve's datagrams
        sink.bind(("127.0.0.1", 0))
        port = sink.getsockname()[1]
        rc = main(["serve", "--source", f"mhomeges:{path}", "--segment", "mhomeges", "--fast", "--print",
                   "--insecure", "--udp", f"127.0.0.1:{port}"])
    assert rc == 0
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def _stand_in(frames) -> Prediction:
    """A deterministic classifier that sends something: the answer depends on the segment's points."""
    n = sum(len(f) for f in frames)
    return Prediction(("push", "wave", "swipe_left")[n % 3], 0.4 + 0.5 * (n % 2))


@pytest.mark.parametrize("classifier", ["bundle", "stand-in"])
def test_same_decisions_as_serve_print(classifier, tmp_path, capsys, monkeypatch):
    """The stream mode's decisions are serve's, label for label and segment for segment."""
    if classifier == "stand-in":
        def load(model, threads=1, backend="onnx"):
            p = Pipeline.load(BUNDLE)
            p.predict = _stand_in
            return p

        monkeypatch.setattr(rs, "load_pipeline", load)
        monkeypatch.setattr(rcli, "load_pipeline", load)
    root = tmp_path / "d"
    for path in (PUSH, DOWN):
        dest = root / path.parent.parent.name / path.parent.name / path.name
        dest.parent.mkdir(parents=True)
        shutil.copyfile(path, dest)
    evaluate_recording_streams(BUNDLE, root, tmp_path / "o", progress=False)
    mine = _rows(tmp_path / "o" / "decisions.csv")
    n_sent = 0
    for path in (PUSH, DOWN):
        served = _serve_print(path, capsys)
        ours = [r for r in mine if r["file"] == path.name]
        first = mhomeges.read_recording(path)[0].frame_index  # serve's stream time 0
        assert len(served) == len(ours) >= 3
        for s, o in zip(served, ours):
            assert (s["label"], s["predicted"], s["reason"], s["sent"]) == \
                   (o["label"], o["predicted"], o["reason"], bool(int(o["sent"])))
            assert s["confidence"] == pytest.approx(float(o["confidence"]), abs=1e-4)
            seg = s["segment"]
            assert seg["frames"] == int(o["frames"])
            assert round(seg["start_s"] / PERIOD_S) + first == int(o["first_frame"])
            assert round(seg["end_s"] / PERIOD_S) + first == int(o["last_frame"])
            n_sent += s["sent"]
    if classifier == "stand-in":
        assert n_sent >= 2  # the comparison covers sent commands and the cooldown, not only rejections


# -- the figures, from known durations ---------------------------------------------------------------------
def test_accuracy_false_commands_and_minutes_from_known_durations(synthetic, tmp_path, monkeypatch):
    _push_everything(monkeypatch)
    res = evaluate_recording_streams(BUNDLE, synthetic, tmp_path / "o", progress=False)
    assert res["mode"] == "stream" and res["n"] == len(REPS) and res["accuracy"] == 1.0
    assert res["errors"] == {"missed": 0, "wrong": 0, "multiple": 0}
    assert res["ignored_last_segment"] == 1
    assert res["decisions"]["segments"] == len(REPS) + 2 + len(DAILY_BURSTS)  # + blip + last segment
    streamed = LAST[1] - REPS[0][0] + 1                      # 170 frames, no gap capped
    idle = streamed - sum(b - a + 1 for a, b in [*REPS, LAST])  # the blip is idle time
    assert res["minutes"]["gesture"] == pytest.approx(streamed * PERIOD_S / 60, abs=1e-4)
    assert res["minutes"]["gesture_idle"] == pytest.approx(idle * PERIOD_S / 60, abs=1e-4)
    assert res["minutes"]["daily"] == pytest.approx(DAILY_FRAMES * PERIOD_S / 60, abs=1e-4)  # 1 minute
    assert res["false_commands"] == {"gesture_idle": 1, "daily": len(DAILY_BURSTS)}
    assert res["false_commands_per_min"]["gesture_idle"] == pytest.approx(1 / (idle * PERIOD_S / 60), rel=1e-3)
    assert res["false_commands_per_min"]["daily"] == pytest.approx(3.0, rel=1e-3)
    assert res["false_commands_per_daily_user"]["U806"]["false_commands"] == 3
    assert res["per_user"] == {"U806": {"accuracy": 1.0, "n": 3}} and set(res["per_distance"]) == {"1.2"}
    rows = _rows(tmp_path / "o" / "predictions.csv")
    assert [(int(r["first_frame"]), int(r["last_frame"]), int(r["frames"])) for r in rows] == \
           [(a, b, b - a + 1) for a, b in REPS]
    assert {(r["truth"], r["answers"], r["outcome"]) for r in rows} == {("push", "push", "correct")}
    # each command's segment ends at its motion's last moving frame: the third repetition's pause is bridged
    sent = [r for r in _rows(tmp_path / "o" / "decisions.csv") if r["file"].endswith("_push.csv.gz")]
    assert [int(r["last_frame"]) for r in sent] == [14, 54, BLIP[1], REPS[2][1], LAST[1]]
    assert [r["verdict"] for r in sent] == ["rep 0", "rep 1", "false command", "rep 2", "last segment"]
    assert json.loads((tmp_path / "o" / "results.json").read_text()) == res
    md = (tmp_path / "o" / "report.md").read_text()
    assert "100.0%" in md and "3.000/min" in md and "| U806 |" in md


def test_distances_do_not_filter_daily_files_users_do(synthetic, tmp_path, monkeypatch):
    _push_everything(monkeypatch)
    res = evaluate_recording_streams(BUNDLE, synthetic, tmp_path / "a", distances=[3.0], progress=False)
    assert res["files"] == {"gesture": 0, "daily": 1} and res["n"] == 0 and res["accuracy"] is None
    assert res["selection"]["unmatched"]["distances"] == [3.0]
    assert res["false_commands_per_min"]["gesture_idle"] is None and res["false_commands"]["daily"] == 3
    res = evaluate_recording_streams(BUNDLE, synthetic, tmp_path / "b", users=["U806"], progress=False)
    assert res["files"] == {"gesture": 1, "daily": 1}


def test_resampled_stream_keeps_repetitions_and_times(synthetic, tmp_path, capsys, monkeypatch):
    _push_everything(monkeypatch)
    fast = Pipeline.load(BUNDLE)
    fast.metadata["radar"] = {"name": "test", "frame_period_s": 0.05}
    fast = fast.save(tmp_path / "fast.wvm")
    assert main(f"evaluate recordings --mode stream --model {fast} --data {synthetic} --out {tmp_path / 'r'} -q"
                .split()) == 2
    err = capsys.readouterr().err
    assert "0.05 s" in err and "--resample" in err and not (tmp_path / "r").exists()
    res = evaluate_recording_streams(fast, synthetic, tmp_path / "r", resample=True, progress=False)
    assert res["frame_period_s"]["resampled"] and res["n"] == len(REPS) and res["accuracy"] == 1.0
    assert res["false_commands"] == {"gesture_idle": 1, "daily": 3}
    assert res["minutes"]["daily"] == pytest.approx(1.0, abs=0.05 / 60 + 1e-9)  # within one frame
    rows = _rows(tmp_path / "r" / "predictions.csv")
    assert [(int(r["first_frame"]), int(r["last_frame"])) for r in rows] == REPS
    assert all(abs(int(r["frames"]) - 2 * (b - a + 1)) <= 2 for r, (a, b) in zip(rows, REPS))


# -- bad input ----------------------------------------------------------------------------------------
def test_bad_input_one_line_exit_2_before_streaming(synthetic, tmp_path, capsys, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("streamed on bad input")

    monkeypatch.setattr(rs, "stream_recording", refuse)
    (tmp_path / "empty").mkdir()
    (tmp_path / "junk" / "longGes_1.2m" / "806").mkdir(parents=True)
    (tmp_path / "junk" / "longGes_1.2m" / "806" / "notes.txt").write_text("x\n")
    base = f"evaluate recordings --mode stream --model {BUNDLE} --out {tmp_path / 'o'} -q"
    cases = [(f"{base} --data {tmp_path / 'empty'}", "no mHomeGes recordings"),
             (f"{base} --data {tmp_path / 'junk'}", "no mHomeGes recordings"),
             (f"{base} --data {tmp_path / 'nowhere'}", "not a folder"),
             (f"{base} --data {synthetic} --users 999", "no recordings"),
             (f"evaluate recordings --mode live --model {BUNDLE} --data {synthetic} --out {tmp_path / 'o'}",
              "invalid choice: 'live'")]
    for argv, word in cases:
        assert main(argv.split()) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "waveman evaluate recordings: error:" in err and word in err, (argv, err)
    assert not (tmp_path / "o").exists()


# -- per participant: enrolment and online adaptation ------------------------------------------------
def test_enrolment_repetitions_are_not_scored(synthetic, tmp_path, monkeypatch):
    _push_everything(monkeypatch)
    taken = {}

    def enrol(pipeline, instances, labels, *, user, min_reps):
        taken.update(user=user, n=len(instances), labels=set(labels), k=min_reps)
        return pipeline

    monkeypatch.setattr(rs, "enroll_person", enrol)
    res = evaluate_recording_streams(BUNDLE, synthetic, tmp_path / "o", progress=False, enroll=1)
    assert taken == {"user": "U806", "n": 1, "labels": {"push"}, "k": 1}  # only push is recorded
    assert res["n"] == len(REPS) - 1 and res["accuracy"] == 1.0  # the first repetition went to enrolment
    assert res["enroll"]["participants"]["U806"] == {"enrolled": True, "repetitions": {"push": 1}}
    assert res["false_commands"]["gesture_idle"] == 1  # the decision on the enrolment repetition is not false
    verdicts = [r["verdict"] for r in _rows(tmp_path / "o" / "decisions.csv") if r["sent"] == "1"
                and r["file"].endswith("_push.csv.gz")]
    assert verdicts[0] == "enrolment" and "rep 0" not in verdicts
    assert "enrolled with their first 1 repetitions" in (tmp_path / "o" / "report.md").read_text()


def test_a_participant_who_cannot_be_enrolled_keeps_the_base_bundle(synthetic, tmp_path, monkeypatch):
    _push_everything(monkeypatch)
    res = evaluate_recording_streams(BUNDLE, synthetic, tmp_path / "o", progress=False, enroll=2)
    u = res["enroll"]["participants"]["U806"]
    assert u["enrolled"] is False and "wave" in u["reason"]  # the bundle's other gestures were never recorded
    assert res["n"] == len(REPS)  # nothing was taken out of the scoring


def test_online_adaptation_and_enrolment_bad_input(synthetic, tmp_path, capsys):
    base = f"evaluate recordings --model {BUNDLE} --data {synthetic} --out {tmp_path / 'o'} -q"
    cases = [(f"{base} --mode stream --adapt online", "reads absolute inputs"),
             (f"{base} --adapt online", "go with --mode stream"),
             (f"{base} --mode stream --threshold 1.5", "confidence_threshold"),
             (f"{base} --mode stream --enroll -1", "--enroll")]
    for argv, word in cases:
        assert main(argv.split()) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and word in err, (argv, err)
    assert not (tmp_path / "o").exists()
