"""``waveman dashboard --ros2 --record``: the live loop's frames and decisions reach a ROS 2
subscriber in another process over loopback DDS, and an MCAP file, as ``serve`` publishes them."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.dashboard.harness import free_port, running
from tests.ros2.loopback import dds_domain  # noqa: F401 (fixture)
from tests.ros2.standin import LanePipeline, tiny_dataset
from waveman.cli import build_parser, main
from waveman.io.sources import open_source
from waveman.ros2 import messages as m

pytest.importorskip("cyclonedds")
pytest.importorskip("rosbags")
pytest.importorskip("mcap_ros2")
SUBSCRIBER = Path(__file__).with_name("subscriber.py")


def _source_frames(spec):
    with open_source(spec, realtime=False) as src:
        return list(src.frames_with_truth())


def _run_dashboard(monkeypatch, tmp_path, argv, until, timeout_s=30.0):
    """Build the dashboard from ``argv`` (stand-in pipeline), serve it until ``until()`` or the source
    ends, close it as ``waveman dashboard`` does; the page's decision messages."""
    import waveman.dashboard.cli as dcli
    from waveman.dashboard.cli import build_dashboard

    monkeypatch.setattr(dcli, "load_pipeline", lambda model, threads=1, backend="onnx": LanePipeline())
    args = build_parser().parse_args(["dashboard", "--port", str(free_port()), "--record-dir", str(tmp_path),
                                      "--fast", *argv])
    dash, cleanup = build_dashboard(args)
    page: list[dict] = []
    emit = dash.emit

    def tap(channel, message):
        if channel == "decision":
            page.append(message)
        emit(channel, message)

    dash.emit = tap
    try:
        with running(dash) as (_, _, errors):
            deadline = time.monotonic() + timeout_s
            while not (until() and dash.source_ended) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert dash.source_ended and dash.source_error is None, dash.status_message()
        assert not errors.messages(), errors.messages()
    finally:
        cleanup()
    return page


def test_dashboard_publishes_points_and_gestures_to_a_ros2_subscriber_and_records_them(
        tmp_path, monkeypatch, dds_domain, capsys):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    data = tiny_dataset(tmp_path / "r.h5")
    got_file, rec = tmp_path / "got.json", tmp_path / "live.mcap"
    sub = subprocess.Popen([sys.executable, str(SUBSCRIBER), str(dds_domain), "3", "25", str(got_file)],
                           stdout=subprocess.PIPE, text=True)
    try:
        assert sub.stdout.readline().strip() == "ready"
        page = _run_dashboard(monkeypatch, tmp_path, ["--source", f"replay:{data}", "--ros2", "--ros2-domain",
                                                      str(dds_domain), "--ros2-wait-s", "10", "--record", str(rec)],
                              until=lambda: sub.poll() is not None)
        sub.wait(timeout=30)
    finally:
        if sub.poll() is None:
            sub.kill()
    assert sub.returncode == 0
    got = json.loads(got_file.read_text())
    # the closing summary of the outputs, as serve prints it
    summary = [json.loads(x) for x in capsys.readouterr().err.splitlines() if x.startswith('{"event": "recorded"')]
    assert summary and summary[0]["messages"][m.POINTS] == len(got[m.POINTS])

    # gestures: the decisions the page shows as accepted, in the JSON of serve --print
    accepted = [d for d in page if d["accepted"]]
    assert [d["label"] for d in accepted] == ["push", "wave", "swipe_right"]
    gestures = [json.loads(g) for g in got[m.GESTURE]]
    assert [(g["label"], g["confidence"], g["user"], g["segment"], g["sent"]) for g in gestures] == \
        [(d["label"], round(d["confidence"], 4), d["user"], d["segment"], True) for d in accepted]
    assert {g["reason"] for g in gestures} == {"accepted (no robot link)"}  # no --udp: nothing to send to
    segments = [json.loads(s) for s in got[m.SEGMENT]]
    assert [(s["label"], s["segment"]) for s in segments] == [(d["label"], d["segment"]) for d in page]
    assert [u["xyz"] for u in got[m.USER]] == [[d["user"][k] for k in "xyz"] for d in accepted]

    # points: every frame of the source, field for field (best effort, yet nothing is lost on loopback)
    frames = _source_frames(f"replay:{data}")
    clouds = got[m.POINTS]
    assert len(clouds) == len(frames) == 180  # 3 samples of 20 frames, 4 gaps of 1.5 s at 20 frames/s
    for cloud, (frame, _) in zip(clouds, frames):
        assert cloud["frame_id"] == "waveman_radar" and cloud["width"] == len(frame)
        assert (cloud["sec"], cloud["nanosec"]) == m.stamp(frame.timestamp)
        for name in m.POINT_FIELDS:
            np.testing.assert_array_equal(np.float32(cloud[name]), getattr(frame, name))

    # the recording holds the same messages, with the source's ground truth beside each frame
    recorded: dict = {}
    with rec.open("rb") as fh:
        for _, channel, _, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            recorded.setdefault(channel.topic, []).append(msg)
    assert [s.data for s in recorded[m.SEGMENT]] == got[m.SEGMENT]
    assert [s.data for s in recorded[m.GESTURE]] == got[m.GESTURE]
    assert len(recorded[m.POINTS]) == len(frames) and len(recorded[m.TRUTH]) == len(frames)
    replayed = _source_frames(f"mcap:{rec}")
    assert len(replayed) == len(frames)
    for (a, ta), (b, tb) in zip(replayed, frames):
        assert a.timestamp == pytest.approx(b.timestamp, abs=1e-9) and ta == tb
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.velocity, b.velocity)


@pytest.mark.parametrize("argv, message", [
    (["--ros2", "--ros2-domain", "233"], "--ros2-domain 233: out of range"),
    (["--ros2", "--ros2-domain", "-1"], "--ros2-domain -1: out of range"),
    (["--ros2-domain", "3"], "--ros2-domain/--ros2-wait-s: need --ros2"),
    (["--ros2", "--ros2-wait-s", "-1"], "--ros2-wait-s: must be >= 0, got -1.0"),
    (["--record", "{tmp}/run.bag"], "--record {tmp}/run.bag: expected a .mcap file name"),
    (["--record", "{tmp}/old.mcap"], "--record {tmp}/old.mcap: file exists (not overwritten)"),
    (["--record", "{tmp}/nosuch/run.mcap"], "--record {tmp}/nosuch/run.mcap: no such folder {tmp}/nosuch"),
])
def test_dashboard_bad_ros2_and_record_options_are_one_line_errors_before_the_source_opens(
        tmp_path, capsys, argv, message):
    old = tmp_path / "old.mcap"
    old.write_bytes(b"kept")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    # the source does not exist: the option is refused before it is opened
    rc = main(["dashboard", "--source", f"replay:{tmp_path}/missing.h5", "--no-model", "--record-dir",
               str(tmp_path), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith(f"waveman dashboard: error: {message.replace('{tmp}', str(tmp_path))}"), err
    assert err.count("\n") == 1 and "Traceback" not in err and "no such file" not in err
    assert old.read_bytes() == b"kept"


def test_dashboard_ros_domain_id_from_the_environment_is_checked(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "400")
    rc = main(["dashboard", "--source", f"replay:{tmp_path}/missing.h5", "--no-model", "--ros2"])
    assert rc == 2 and "waveman dashboard: error: ROS_DOMAIN_ID 400: out of range" in capsys.readouterr().err


class _Outputs:
    def __init__(self):
        self.decisions = []

    def decision(self, d):
        self.decisions.append(json.loads(m.decision_json(d)))  # what the topics carry


class _Sender:
    def __init__(self, fail=False):
        self.fail, self.seq = fail, 0

    def gesture(self, label, confidence, user):
        if self.fail:
            raise OSError("no route to host")
        self.seq += 1
        return {"seq": self.seq}


@pytest.mark.parametrize("sender, hold, sent, reason, seq", [
    (None, None, True, "accepted (no robot link)", None),
    (_Sender(), None, True, "sent", 1),
    (_Sender(fail=True), None, False, "not sent: no route to host", None),
    (_Sender(), "recording", False, "not sent: recording", None),
])
def test_a_decision_is_published_as_sent_only_when_the_page_lets_it_go(sender, hold, sent, reason, seq):
    from tests.dashboard.standins import FixedPipeline, ScriptedSource
    from waveman.dashboard.live import LiveProcessor
    from waveman.runtime.serve import Recogniser

    outputs, page = _Outputs(), []
    live = LiveProcessor(lambda channel, msg: page.append(msg) if channel == "decision" else None,
                         Recogniser(FixedPipeline("wave"), 0.05), sender=sender, hold_commands=lambda: hold,
                         outputs=outputs)
    for frame in ScriptedSource([(1.0, 1.0)], realtime=False, stop_after_s=4.0):
        live.push(frame)
    assert len(outputs.decisions) == len(page) == 1
    d, shown = outputs.decisions[0], page[0]
    assert (d["label"], d["sent"], d["reason"], d["seq"]) == ("wave", sent, reason, seq)
    if reason != "sent":
        assert shown["reason"] == reason
    assert d["segment"] == shown["segment"] and 15 <= d["segment"]["frames"] <= 30  # the 1 s gesture


def test_without_a_model_the_segments_are_published_as_none():
    from tests.dashboard.standins import ScriptedSource
    from waveman.dashboard.live import LiveProcessor
    from waveman.runtime.segment import GestureSegmenter

    outputs = _Outputs()
    live = LiveProcessor(lambda channel, msg: None, segmenter=GestureSegmenter(), outputs=outputs)
    for frame in ScriptedSource([(1.0, 1.0), (3.5, 1.0)], realtime=False, stop_after_s=6.0):
        live.push(frame)
    assert [(d["label"], d["sent"], d["reason"]) for d in outputs.decisions] == [("none", False, "no model loaded")] * 2
    starts = [d["segment"]["start_s"] for d in outputs.decisions]  # the 0.15 s pre-roll before each motion
    assert 0.8 <= starts[0] <= 1.05 and 3.3 <= starts[1] <= 3.55, starts
