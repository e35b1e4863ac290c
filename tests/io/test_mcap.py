"""``serve --record`` writes a ROS 2 MCAP that an independent decoder reads; ``mcap:`` replays it
frame for frame; bad recordings get a clear error or a counted, reported skip."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from tests.ros2.standin import serve_printing, tiny_dataset
from waveman.io.sources import open_source
from waveman.ros2 import messages as m

pytest.importorskip("rosbags")
pytest.importorskip("mcap")


def _frames(spec):
    with open_source(spec, realtime=False) as src:
        return list(src.frames_with_truth()), src.frame_period_s


@pytest.fixture
def recording(tmp_path, monkeypatch, capsys):
    data = tiny_dataset(tmp_path / "r.h5")
    rec = tmp_path / "run.mcap"
    rc, printed, err = serve_printing(monkeypatch, capsys, ["--source", f"replay:{data}", "--record", str(rec)])
    assert rc == 0
    return data, rec, printed, err


def test_record_is_read_back_by_mcap_ros2_support(recording):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    data, rec, printed, _ = recording
    (source_frames, _) = _frames(f"replay:{data}")
    got: dict = {}
    with rec.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, msg in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert schema.name == m.TOPIC_TYPES[channel.topic]
            got.setdefault(channel.topic, []).append(msg)
    assert [json.loads(s.data) for s in got[m.SEGMENT]] == printed
    assert [json.loads(s.data) for s in got[m.GESTURE]] == [d for d in printed if d["sent"]]
    assert len(got[m.USER]) == 3 and got[m.USER][0].header.frame_id == "waveman_radar"
    clouds = got[m.POINTS]
    assert len(clouds) == len(source_frames)
    for cloud, (frame, _) in zip(clouds, source_frames):
        assert cloud.width == len(frame) and cloud.header.frame_id == "waveman_radar"
        assert [f.name for f in cloud.fields] == list(m.POINT_FIELDS)
        table = np.frombuffer(bytes(cloud.data), "<f4").reshape(-1, 6) if cloud.width else np.zeros((0, 6))
        np.testing.assert_array_equal(table[:, 0], frame.x)
        np.testing.assert_array_equal(table[:, 3], frame.velocity)
        np.testing.assert_array_equal(table[:, 4], frame.snr)
    assert len(got[m.TRUTH]) == len(source_frames)  # the replay source knows every frame's truth


def test_mcap_source_replays_frame_for_frame_with_truth(recording, monkeypatch, capsys):
    data, rec, printed, _ = recording
    original, period = _frames(f"replay:{data}")
    log = io.StringIO()
    from waveman.io.sources import open_mcap

    with open_mcap(f"mcap:{rec}", rec, realtime=False, log=log) as src:
        replayed = list(src.frames_with_truth())
        assert src.frame_period_s == period
    assert log.getvalue() == ""  # nothing unknown, nothing malformed
    assert len(replayed) == len(original)
    for (a, ta), (b, tb) in zip(original, replayed):
        assert len(a) == len(b) and b.timestamp == pytest.approx(a.timestamp, abs=1e-9)
        for name in m.POINT_FIELDS:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        np.testing.assert_allclose(b.range, a.range, atol=1e-5)  # derived again from x, y, z
        assert tb == ta
    # and serving the recording decides as serving its source did
    rc, again, _ = serve_printing(monkeypatch, capsys, ["--source", f"mcap:{rec}"])
    assert rc == 0
    assert [(d["label"], d["sent"], d["truth"]) for d in again] == [(d["label"], d["sent"], d["truth"]) for d in printed]


def test_unknown_topics_are_skipped_and_said(tmp_path):
    from mcap.writer import Writer

    from waveman.io.sources import open_mcap
    from waveman.radar.pointcloud import PointCloud
    from waveman.ros2.record import McapRecorder

    path = tmp_path / "mixed.mcap"
    rec = McapRecorder(path, 0.05)
    for k in range(4):
        rec.frame(PointCloud.from_xyz([0.1 * k], [1.0], [0.0], [0.2], [1.0], snr=[7.0], timestamp=0.05 * k))
    w: Writer = rec._w  # a foreign topic in the same file
    schema = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
    ch = w.register_channel("/camera/info", "cdr", schema)
    for k in range(5):
        w.add_message(ch, log_time=k, data=b"\x00\x01\x00\x00\x01\x00\x00\x00\x00", publish_time=k)
    rec.close()
    log = io.StringIO()
    with open_mcap(f"mcap:{path}", path, realtime=False, log=log) as src:
        frames = [f for f, _ in src.frames_with_truth()]
    assert [round(float(f.x[0]), 3) for f in frames] == [0.0, 0.1, 0.2, 0.3]
    line = json.loads(log.getvalue())
    assert line["event"] == "mcap_skipped" and line["topics"] == {"/camera/info": 5}


def test_bad_recordings_get_one_line_errors(tmp_path, monkeypatch, capsys):
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not an mcap file" * 10)
    rc, _, err = serve_printing(monkeypatch, capsys, ["--source", f"mcap:{garbage}"])
    assert rc == 2 and "waveman serve: error: source mcap:" in err and "not a readable MCAP" in err
    assert "Traceback" not in err
    from waveman.ros2.record import McapRecorder

    empty = tmp_path / "empty.mcap"
    McapRecorder(empty, 0.05).close()
    rc, _, err = serve_printing(monkeypatch, capsys, ["--source", f"mcap:{empty}"])
    assert rc == 2 and "no /waveman/points topic" in err
    rc, _, err = serve_printing(monkeypatch, capsys, ["--source", f"mcap:{tmp_path / 'missing.mcap'}"])
    assert rc == 2 and "no such file" in err


def test_record_never_overwrites(tmp_path, monkeypatch, capsys):
    data = tiny_dataset(tmp_path / "r.h5")
    keep = tmp_path / "keep.mcap"
    keep.write_bytes(b"precious")
    rc, _, err = serve_printing(monkeypatch, capsys, ["--source", f"replay:{data}", "--record", str(keep)])
    assert rc == 2 and "file exists" in err and keep.read_bytes() == b"precious"
    rc, _, err = serve_printing(monkeypatch, capsys, ["--source", f"replay:{data}", "--record", str(tmp_path / "x.bag")])
    assert rc == 2 and "expected a .mcap file name" in err
