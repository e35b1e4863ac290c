"""`waveman collect` and `waveman dashboard` from the command line, on a replay: source."""

import json
import math
import os
import signal
import subprocess
import sys
import time
import urllib.request

import pytest

from waveman.cli import main
from waveman.io.dataset import open_dataset

from .harness import free_port


def test_collect_records_the_prompted_gestures(replay, tmp_path, capsys):
    out = tmp_path / "my_room.h5"
    rc = main(["collect", "--source", f"replay:{replay}", "--fast", "--out", str(out), "--gestures", "wave,push",
               "--repetitions", "2", "--position-name", "sofa", "--participant", "R003", "--countdown-s", "1",
               "--yes"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "perform WAVE now: 1, go!" in err and "perform PUSH now: 1, go!" in err
    ds = open_dataset(out)
    assert list(ds.meta["label"]) == ["wave", "wave", "push", "push"]
    assert set(ds.meta["position"]) == {"sofa"} and set(ds.meta["participant"]) == {"R003"}
    assert set(ds.meta["fidelity"]) == {"recorded"}
    # the measured position is the alignment's estimate from the moving points: the stand-in's hand,
    # 0.3 m right of a body at 2.5 m, +10 deg
    hand_x, hand_y = 2.5 * math.sin(math.radians(10.0)) + 0.3, 2.5 * math.cos(math.radians(10.0))
    assert all(abs(d - math.hypot(hand_x, hand_y)) < 0.2 for d in ds.meta["distance_m"])
    assert all(abs(a - math.degrees(math.atan2(hand_x, hand_y))) < 3.0 for a in ds.meta["azimuth_deg"])


def test_collect_stops_with_code_1_when_the_source_ends_early(replay, tmp_path, capsys):
    out = tmp_path / "short.h5"
    rc = main(["collect", "--source", f"replay:{replay}", "--fast", "--out", str(out), "--gestures", "wave",
               "--repetitions", "50", "--countdown-s", "0.5", "--yes"])
    assert rc == 1
    assert "stopped: 6 repetitions saved" in capsys.readouterr().err
    assert len(open_dataset(out)) == 6


@pytest.mark.parametrize("argv, message", [
    (["--gestures", "wave,jump"], "gestures: 'jump' is unknown"),
    (["--repetitions", "0"], "repetitions"),
    (["--segment", "nosuch"], "--segment"),
])
def test_collect_bad_arguments_name_the_option(replay, tmp_path, capsys, argv, message):
    rc = main(["collect", "--source", f"replay:{replay}", "--out", str(tmp_path / "x.h5"), *argv])
    assert rc == 2
    assert message in capsys.readouterr().err


def test_collect_refuses_to_append_to_a_non_dataset(replay, tmp_path, capsys):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    assert main(["collect", "--source", f"replay:{replay}", "--out", str(bad), "--yes"]) == 2
    assert "not a readable HDF5" in capsys.readouterr().err


def test_dashboard_command_serves_on_loopback_and_stops_cleanly_on_ctrl_c(replay, tmp_path):
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "waveman.cli", "dashboard", "--source", f"replay:{replay}",
                             "--no-model", "--port", str(port), "--record-dir", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        status = None
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/status", timeout=1) as r:
                    status = json.loads(r.read())
                if status["frames"] > 20:
                    break
            except OSError:
                pass
            time.sleep(0.2)
        assert status is not None and status["frames"] > 20, (status, proc.poll())
        assert status["model"] is False
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "ERROR" not in err, err
    assert f"http://127.0.0.1:{port}/" in err


def test_dashboard_bad_source_fails_before_serving(tmp_path, capsys):
    assert main(["dashboard", "--source", f"replay:{tmp_path}/missing.h5", "--no-model"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_dashboard_command_shows_the_state_of_a_real_sim_robot_bridge(replay, tmp_path):
    """`waveman dashboard --robot HOST:PORT --udp ...` next to `waveman robot --backend sim --state-http HOST:PORT`:
    the page's robot messages carry the bridge's own state, and the dashboard's heartbeats reach the bridge."""
    ws_client = pytest.importorskip("websockets.sync.client")
    from .harness import sim_robot_bridge

    key_file = tmp_path / "key"
    key_file.write_text("cli-robot-key\n")
    port = free_port()
    with sim_robot_bridge(key_file) as (udp, state_address, bridge):
        proc = subprocess.Popen([sys.executable, "-m", "waveman.cli", "dashboard", "--source", f"replay:{replay}",
                                 "--no-model", "--port", str(port), "--record-dir", str(tmp_path),
                                 "--robot", state_address, "--udp", f"{udp[0]}:{udp[1]}", "--key-file", str(key_file)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, "OMP_NUM_THREADS": "1"})
        try:
            robot = None
            deadline = time.monotonic() + 20
            while robot is None and time.monotonic() < deadline and proc.poll() is None:
                try:
                    with ws_client.connect(f"ws://127.0.0.1:{port}/ws", open_timeout=2) as ws:
                        while time.monotonic() < deadline:
                            m = json.loads(ws.recv(timeout=max(0.01, deadline - time.monotonic())))
                            if m["type"] == "robot":
                                robot = m
                                break
                except (OSError, TimeoutError):
                    time.sleep(0.2)
            assert robot is not None, proc.poll()
            assert robot["ok"], robot
            assert robot["state"] == {"event": "state", "x_m": 0.0, "y_m": 0.0, "heading_deg": 0.0,
                                      "action": "idle", "moving": False}
        finally:
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err
        assert "Traceback" not in err, err
    assert bridge.log[0]["event"] == "link" and bridge.log[0]["state"] == "up", bridge.log


@pytest.mark.parametrize("argv, message", [
    (["--trail-frames", "-1"], "--trail-frames: must be in 0..100, got -1"),
    (["--trail-frames", "101"], "--trail-frames: must be in 0..100, got 101"),
    (["--rd-half-life-s", "-0.5"], "--rd-half-life-s: must be in 0..60 s, got -0.5"),
    (["--rd-half-life-s", "nan"], "--rd-half-life-s: must be in 0..60 s, got nan"),
])
def test_dashboard_bad_view_settings_name_the_option(replay, tmp_path, capsys, argv, message):
    assert main(["dashboard", "--source", f"replay:{replay}", "--no-model", "--record-dir", str(tmp_path),
                 *argv]) == 2
    err = capsys.readouterr().err
    assert err == f"waveman dashboard: error: {message}\n", err


def test_dashboard_adapt_online_gives_every_recogniser_one_adapter(replay, tmp_path, monkeypatch):
    """`waveman dashboard --adapt online`: the recognisers of every (re)started source share one online
    adapter, so a person's sessions outlive a restart; it is closed with the dashboard."""
    import numpy as np

    import waveman.dashboard.cli as dcli
    from waveman.cli import build_parser

    class Adaptive:  # what OnlineAdapter reads of an adaptive bundle
        adaptive, frame_period_s, model, session_prior = True, None, None, {"anchor_inputs": None}

    monkeypatch.setattr(dcli, "load_pipeline", lambda model, threads=1, backend="onnx": Adaptive())
    args = build_parser().parse_args(["dashboard", "--source", f"replay:{replay}", "--fast", "--adapt", "online",
                                      "--port", str(free_port()), "--record-dir", str(tmp_path)])
    dash, cleanup = dcli.build_dashboard(args)
    try:
        a, b = dash.recogniser_factory(), dash.recogniser_factory()
        assert a is not b and a.adapter is b.adapter and a.adapter is not None
        assert a.adapter.pipeline is not None and not a.adapter.self_training
        assert np.isfinite(a.adapter.config.radius_m)
    finally:
        cleanup()
