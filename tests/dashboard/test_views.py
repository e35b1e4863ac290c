"""The engineer's views over the WebSocket, without a browser: the trail setting and range-Doppler
axes in the layout, the range-Doppler map in the frame messages, the link states."""

import base64
import json
import time

import numpy as np
import pytest

from waveman.dashboard.rangedoppler import RangeDopplerConfig

from .harness import running, standin_dashboard
from .standins import LinkedSource, RobotStatePoll, ScriptedSource
from .test_server import get_json, receive_until

websockets_sync = pytest.importorskip("websockets.sync.client")

RD = RangeDopplerConfig(max_range_m=5.0, max_velocity_mps=3.0, range_bins=50, velocity_bins=30, half_life_s=0.5)


def test_layout_carries_the_trail_and_the_range_doppler_axes_and_frames_carry_the_map(tmp_path):
    src = ScriptedSource(events=[], distance_m=3.0)  # a still person at 3 m on boresight
    with running(standin_dashboard(source=src, tmp_path=tmp_path, trail_frames=5, range_doppler=RD)) \
            as (base, dash, errors):
        layout = get_json(base, "/api/layout")
        assert layout["trail_frames"] == 5
        assert layout["range_doppler"] == {"max_range_m": 5.0, "max_velocity_mps": 3.0, "range_bins": 50,
                                           "velocity_bins": 30, "half_life_s": 0.5}
        with websockets_sync.connect(f"ws://{base}/ws") as ws:
            frame, _ = receive_until(ws, lambda m: m["type"] == "frame" and m["i"] >= 20, 4.0)
        cells = np.frombuffer(base64.b64decode(frame["rd"]["b64"]), dtype=np.uint8).reshape(50, 30)
        r_bin, v_bin = np.unravel_index(np.argmax(cells), cells.shape)
        # the torso: range 3.0 m (+- the stand-in's 0.35 m of height spread), still (|v| ~ 0.02 m/s)
        assert abs((r_bin + 0.5) * 0.1 - 3.0) <= 0.15, r_bin
        assert abs((v_bin + 0.5) * 0.2 - 3.0) <= 0.2, v_bin
        # 30 points a frame for >= 20 frames with a half-life of 10 frames: the peak cell holds many
        assert cells.max() == 255 and frame["rd"]["peak"] > 10
        assert not np.any(cells[:20]) and not np.any(cells[40:])  # nothing nearer than 2 m or beyond 4 m
        assert not errors.records, errors.messages()


def next_link(ws, predicate, timeout_s=3.0):
    m, _ = receive_until(ws, lambda m: m["type"] == "link" and predicate(m), timeout_s)
    return m


def test_link_messages_follow_the_sources_report_and_the_robot_polls(tmp_path):
    src = LinkedSource(events=[])
    robot_state = RobotStatePoll()
    with running(standin_dashboard(source=src, tmp_path=tmp_path, robot_state=robot_state)) as (base, dash, errors):
        with websockets_sync.connect(f"ws://{base}/ws") as ws:
            m = next_link(ws, lambda m: m["radar"]["frames"] > 0 and m["robot"]["polls"] > 0)
            assert m["radar"]["state"] == "up" and m["radar"]["reported"] and m["radar"]["lost_frames"] == 0
            assert m["robot"]["state"] == "up" and m["robot"]["age_s"] < 0.5
            src.link.up, src.link.lost_frames, src.link.reconnects = False, 7, 1
            src.link.error = "serial port closed"
            robot_state.ok = False
            t0 = time.monotonic()
            m = next_link(ws, lambda m: m["radar"]["state"] == "down" and m["robot"]["state"] == "down")
            assert time.monotonic() - t0 < 1.0  # a link message every 0.25 s, a robot poll every 0.25 s
            assert (m["radar"]["lost_frames"], m["radar"]["reconnects"], m["radar"]["detail"]) == \
                (7, 1, "serial port closed")
            assert "connection refused" in m["robot"]["error"] and m["robot"]["age_s"] < 1.5
        assert get_json(base, "/api/status")["link"]["radar"]["state"] == "down"
        assert not errors.records, errors.messages()


def test_a_source_without_a_link_is_up_then_down_when_its_stream_ends(tmp_path):
    src = ScriptedSource(events=[], stop_after_s=0.5)
    with running(standin_dashboard(source=src, tmp_path=tmp_path)) as (base, dash, errors):
        with websockets_sync.connect(f"ws://{base}/ws") as ws:
            m = next_link(ws, lambda m: m["radar"]["state"] == "ended", 4.0)
            assert not m["radar"]["reported"] and m["radar"]["frames"] == 10
            assert m["robot"] == {"state": "none", "detail": "no robot"}
        assert not errors.records, errors.messages()


@pytest.mark.parametrize("trail", [-1, 101, 2.5, True])
def test_a_bad_trail_length_names_the_setting(trail):
    with pytest.raises(ValueError, match="trail_frames: must be an integer in 0..100"):
        standin_dashboard(trail_frames=trail)


def test_frame_messages_stay_small_with_the_map(tmp_path):
    # 64 x 64 cells as base64 bytes: ~5.5 kB, not the ~16 kB of a JSON list of numbers
    from waveman.dashboard.live import LiveProcessor
    from waveman.dashboard.rangedoppler import RangeDopplerMap

    out = []
    live = LiveProcessor(lambda ch, m: out.append(m), range_doppler=RangeDopplerMap(RangeDopplerConfig(6.4, 6.4)))
    for frame in ScriptedSource(events=[(0.0, 1.0)], realtime=False, stop_after_s=0.5):
        live.push(frame)
    sizes = [len(json.dumps(m["rd"])) for m in out if m["type"] == "frame"]
    assert max(sizes) < 6000, max(sizes)
