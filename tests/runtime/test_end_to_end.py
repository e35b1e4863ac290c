"""End to end: scripted simulated room -> `waveman serve` -> UDP loopback -> `waveman robot --backend log`.

Both ends run as separate processes, as deployed. The executed actions must match the script's
gestures (>= 90 %), nothing may fire during non-gesture motion, and with 10 % of the frames
dropped the accuracy may fall by at most 5 points.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from waveman.runtime.demo import tour_script

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]


def model_path() -> str | None:
    """The trained test model: $WAVEMAN_TEST_MODEL, else the bundled default."""
    env = os.environ.get("WAVEMAN_TEST_MODEL")
    if env:
        return env
    bundled = ROOT / "src" / "waveman" / "assets" / "default.wvm"
    return str(bundled) if bundled.is_file() else None


def script_text() -> str:
    """Every gesture at every position (30), with non-gesture motion after every third (10)."""
    return tour_script(seed=11)


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def run_loop(tmp_path: Path, model: str, drop: float = 0.0) -> dict:
    key = tmp_path / "key"
    key.write_text("end-to-end test key\n")
    script = tmp_path / "room.toml"
    script.write_text(script_text())
    port = free_port()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("WAVEMAN_KEY", None)
    robot = subprocess.Popen([sys.executable, "-m", "waveman.robot", "--listen", f"127.0.0.1:{port}",
                              "--key-file", str(key), "--backend", "log", "--max-actions-per-s", "100"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert json.loads(robot.stderr.readline())["event"] == "listening"
        serve = subprocess.run([sys.executable, "-m", "waveman.cli", "serve", "--source", f"sim:{script}",
                                "--model", model, "--udp", f"127.0.0.1:{port}", "--key-file", str(key),
                                "--fast", "--print", "--seed", "5", "--drop-frames", str(drop)],
                               capture_output=True, text=True, env=env, timeout=600)
        assert serve.returncode == 0, serve.stderr[-3000:]
        time.sleep(0.3)
        robot.terminate()
        out, err = robot.communicate(timeout=30)
    finally:
        robot.kill()
    decisions = [json.loads(line) for line in serve.stdout.splitlines() if line.startswith("{")]
    actions = [json.loads(line) for line in out.splitlines()]
    return score(decisions, actions, script_text())


def score(decisions: list[dict], actions: list[dict], text: str) -> dict:
    import tomllib

    events = tomllib.loads(text)["events"]
    by_seq = {a["seq"]: a for a in actions if a.get("gesture")}
    fired: dict[int, list[str]] = {}
    false_fires = []
    for d in decisions:
        a = by_seq.get(d["seq"])
        if a is None:
            continue
        truth = d.get("truth") or {}
        if truth.get("gesture") is None:
            false_fires.append((d["t_s"], a["gesture"], truth))
        else:
            fired.setdefault(truth["event"], []).append(a["gesture"])
    gesture_events = [i for i, e in enumerate(events) if "gesture" in e]
    correct = sum(fired.get(i) == [events[i]["gesture"]] for i in gesture_events)
    return {"accuracy": correct / len(gesture_events), "false_fires": false_fires, "fired": fired,
            "actions": len(by_seq), "n": len(gesture_events)}


@pytest.fixture(scope="module")
def model():
    path = model_path()
    if path is None:
        pytest.skip("no trained model (set WAVEMAN_TEST_MODEL or bundle src/waveman/assets/default.wvm)")
    return path


def test_scripted_room_end_to_end(tmp_path, model):
    clean = run_loop(tmp_path, model)
    assert clean["false_fires"] == [], clean["false_fires"]
    assert clean["accuracy"] >= 0.90, clean
    lossy = run_loop(tmp_path, model, drop=0.10)
    assert lossy["false_fires"] == [], lossy["false_fires"]
    assert clean["accuracy"] - lossy["accuracy"] <= 0.05, (clean["accuracy"], lossy["accuracy"])
