"""``collect --record``: the streamed frames in a ROS 2 MCAP, with the accepted repetitions'
gestures as ground truth, replayed frame for frame by ``mcap:``."""

import json
from collections import defaultdict

import numpy as np
import pytest

from waveman.cli import main
from waveman.dashboard.collect import CollectionPlan, CollectionSession
from waveman.dashboard.collect_record import QUIET, CollectRecorder, hold_s
from waveman.io.dataset import open_dataset
from waveman.io.sources import open_source
from waveman.runtime.segment import GestureSegmenter

from .standins import ScriptedSource

pytest.importorskip("rosbags")
pytest.importorskip("mcap_ros2")


class Written:
    """Stands in for the ROS 2 outputs: what was written, and the stream time it was written at."""

    def __init__(self):
        self.items, self.now = [], None

    def frame(self, frame, truth):
        self.items.append((frame, truth, self.now))


def test_collect_record_writes_the_stream_with_the_saved_repetitions_as_truth(replay, tmp_path, capsys):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out, rec = tmp_path / "room.h5", tmp_path / "room.mcap"
    rc = main(["collect", "--source", f"replay:{replay}", "--fast", "--out", str(out), "--gestures", "wave,push",
               "--repetitions", "2", "--position-name", "sofa", "--participant", "R003", "--countdown-s", "1",
               "--yes", "--record", str(rec)])
    err = capsys.readouterr().err
    assert rc == 0, err
    ds = open_dataset(out)
    assert list(ds.meta["label"]) == ["wave", "wave", "push", "push"]

    # an independent decoder reads it: ROS 2 profile, PointCloud2 and String in CDR
    clouds, truths = [], []
    with rec.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            (clouds if channel.topic == "/waveman/points" else truths).append(msg)
    with open_source(f"replay:{replay}", realtime=False) as src:
        streamed = [f for f, _ in src.frames_with_truth()][:len(clouds)]
    assert len(clouds) == len(streamed) > 200  # four repetitions at 20 frames/s, every frame in order
    for cloud, frame in zip(clouds, streamed):
        table = np.frombuffer(bytes(cloud.data), "<f4").reshape(-1, 6)
        np.testing.assert_array_equal(table[:, 0], frame.x)
        np.testing.assert_array_equal(table[:, 3], frame.velocity)
    assert len(truths) == len(clouds)  # every frame's fate was known by the end: no redo here

    # mcap: replays it frame for frame; the active frames are exactly the saved samples, labelled
    with open_source(f"mcap:{rec}", realtime=False) as src:
        replayed = list(src.frames_with_truth())
    assert len(replayed) == len(clouds)
    events = defaultdict(list)
    for (frame, truth), original in zip(replayed, streamed):
        assert frame.timestamp == pytest.approx(original.timestamp, abs=1e-9)
        np.testing.assert_array_equal(frame.y, original.y)
        if truth["active"]:
            events[truth["event"]].append((frame, truth))
        else:
            assert truth == QUIET
    assert sorted(events) == [0, 1, 2, 3]
    for k in range(4):
        frames, labels = zip(*events[k])
        assert {(t["gesture"], t["position"], t["participant"], t["repetition"]) for t in labels} == \
            {(ds.meta["label"][k], "sofa", "R003", ds.meta["repetition"][k])}
        sample = ds[k]
        assert len(frames) == len(sample.frames)
        for a, b in zip(frames, sample.frames):
            np.testing.assert_array_equal(a.x, b.x)
    summary = [json.loads(x) for x in err.splitlines() if x.startswith('{"event": "recorded_truth"')]
    assert summary == [{"event": "recorded_truth", "repetitions": 4,
                        "frames": {"labelled": sum(len(ds[k].frames) for k in range(4)),
                                   "quiet": len(clouds) - sum(len(ds[k].frames) for k in range(4))}}]


def _drive(session, recorder, written, source, answer=None):
    for frame in source:
        written.now = frame.timestamp
        recorder.frame(frame)
        session.push(frame)
        if session.state == "review" and answer is not None:
            answer(session)
        if session.done:
            break
    recorder.close()


def test_a_redone_repetition_has_no_truth_and_frames_wait_no_longer_than_a_segment(tmp_path):
    plan = CollectionPlan(out=tmp_path / "r.h5", gestures=("beckon",), repetitions=2, countdown_s=0.5, timeout_s=5.0)
    session = CollectionSession(plan, GestureSegmenter())
    written = Written()
    recorder = CollectRecorder(written, plan, hold_s(session.segmenter))
    takes = []
    session.on_take = lambda take, verdict: (takes.append((verdict, [f.timestamp for f in take.frames])),
                                             recorder.take(take, verdict))
    answers = ["redo", "accept", "accept"]
    pushed = []
    src = ScriptedSource([(1.5 + 2.5 * k, 1.0) for k in range(10)], realtime=False, stop_after_s=60)
    _drive(session, recorder, written, (pushed.append(f) or f for f in src),
           answer=lambda s: getattr(s, answers.pop(0))())
    assert session.state == "done" and not answers
    assert [v for v, _ in takes] == ["captured", "discarded", "captured", "accepted", "captured", "accepted"]
    # every frame the session saw, once, in stream order
    assert [f.timestamp for f, _, _ in written.items] == [f.timestamp for f in pushed]
    redone = set(takes[0][1])
    saved = {t: k for k, (_, ts) in enumerate(takes[3::2]) for t in ts}
    ds = open_dataset(plan.out)
    for frame, truth, now in written.items:
        if frame.timestamp in redone:
            assert truth is None
        elif frame.timestamp in saved:
            assert truth["event"] == saved[frame.timestamp] and truth["gesture"] == "beckon" and truth["active"]
        else:
            assert truth == QUIET
            if now is not None and now < pushed[-1].timestamp:  # not the final flush
                assert now - frame.timestamp <= recorder.hold_s + 0.05 + 1e-9
    assert sum(t is None for _, t, _ in written.items) == len(redone) > 5
    assert sum(len(ds[k].frames) for k in range(len(ds))) == len(saved)
    assert recorder.counts == {"unknown": len(redone), "labelled": len(saved),
                               "quiet": len(pushed) - len(redone) - len(saved)}


def test_a_repetition_left_unanswered_is_written_without_truth_after_max_hold_s(tmp_path):
    plan = CollectionPlan(out=tmp_path / "r.h5", gestures=("wave",), repetitions=1, countdown_s=0.5, timeout_s=5.0)
    session = CollectionSession(plan, GestureSegmenter())
    written = Written()
    recorder = CollectRecorder(written, plan, hold_s(session.segmenter), max_hold_s=10.0)
    session.on_take = recorder.take
    _drive(session, recorder, written, ScriptedSource([(1.5, 1.0)], realtime=False, stop_after_s=30))
    assert session.state == "review"  # nobody answered
    take = {f.timestamp for f in session.take.frames}
    held = [(f, t, now) for f, t, now in written.items if f.timestamp in take]
    assert len(held) == len(take) > 10 and all(t is None for _, t, _ in held)
    assert all(10.0 < now - f.timestamp <= 10.05 + 1e-9 for f, _, now in held)  # bounded, not until the end
    assert recorder.counts["unlabelled"] == len(take)
    assert len(written.items) == 600 and all(t == QUIET for f, t, _ in written.items if f.timestamp not in take)


@pytest.mark.parametrize("name, message", [
    ("run.bag", "--record {p}: expected a .mcap file name"),
    ("old.mcap", "--record {p}: file exists (not overwritten)"),
])
def test_collect_bad_record_file_is_refused_before_the_source_opens(tmp_path, capsys, name, message):
    old = tmp_path / "old.mcap"
    old.write_bytes(b"kept")
    p = tmp_path / name
    rc = main(["collect", "--source", f"replay:{tmp_path}/missing.h5", "--out", str(tmp_path / "x.h5"),
               "--record", str(p)])
    assert rc == 2 and capsys.readouterr().err == f"waveman collect: error: {message.format(p=p)}\n"
    assert old.read_bytes() == b"kept" and not (tmp_path / "x.h5").exists()
