"""The robot bridge alone: Python 3.8 is enough (vermin), it imports nothing outside its package,
and the ``make bridge`` zipapp runs in a clean venv holding only the standard library."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from waveman import labels
from waveman.robot import config, protocol
from waveman.robot.behaviours import load_behaviours
from waveman.robot.config import ConfigError
from waveman.robot.pack import build_zipapp

ROOT = Path(__file__).resolve().parents[2]
ROBOT = ROOT / "src" / "waveman" / "robot"


def _vermin(*args: str) -> tuple[int, str]:
    run = "import sys; from vermin import main; sys.argv[0] = 'vermin'; sys.exit(main())"  # no vermin.__main__
    proc = subprocess.run([sys.executable, "-c", run, "--no-tips", "--violations", "-t=3.8-", *args],
                          capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stdout + proc.stderr


def _minimum(output: str) -> tuple[int, ...]:
    m = re.search(r"Minimum required versions: ([\d.]+)", output)
    assert m, output
    return tuple(int(x) for x in m.group(1).split("."))


def test_vermin_says_python_3_8_is_enough():
    code, out = _vermin(str(ROBOT))
    assert code == 0, out
    assert _minimum(out) <= (3, 8)
    # annotations are not evaluated where the module says so; the other modules' are, and checked as code
    evaluated = [p for p in ROBOT.rglob("*.py") if "from __future__ import annotations" not in p.read_text()]
    code, out = _vermin("--eval-annotations", *map(str, evaluated))
    assert code == 0, out
    assert _minimum(out) <= (3, 8)


def test_the_gestures_of_the_protocol_are_waveman_labels():
    assert protocol.GESTURES == labels.GESTURES


def test_the_bridge_imports_nothing_outside_its_package():
    code = ("import sys; import waveman.robot.cli, waveman.robot.bridge, waveman.robot.behaviours, "
            "waveman.robot.backends.sim, waveman.robot.state_http; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numpy', 'torch', 'waveman')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True).stdout
    modules = eval(out)  # a printed list of module names
    assert modules and all(m == "waveman" or m.startswith("waveman.robot") for m in modules), modules


def test_json_behaviours_and_toml_without_a_toml_parser(tmp_path, monkeypatch):
    js = tmp_path / "b.json"
    js.write_text(json.dumps({"wave": {"action": "hello", "kind": "arm", "arm_action": "clap"}}))
    assert load_behaviours(js)["wave"].arm_action == "clap"
    toml = tmp_path / "b.toml"
    toml.write_text('[wave]\naction = "hello"\nkind = "arm"\n')
    assert load_behaviours(toml)["wave"].action == "hello"
    monkeypatch.setattr(config, "_toml_loader", lambda: None)  # Python < 3.11 without tomli
    with pytest.raises(ConfigError, match=r"needs Python 3.11 or the tomli package .*write the behaviours as JSON"):
        load_behaviours(toml)
    assert load_behaviours(js)["wave"].action == "hello"
    bad = tmp_path / "bad.json"
    bad.write_text('{"wave": {"action": "x", "kind": "fly"}}')
    with pytest.raises(ConfigError, match=r"wave.kind: 'fly' is not one of"):
        load_behaviours(bad)
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_behaviours(bad)


def _build(out: Path) -> Path:
    """The zipapp as the README says to build it: ``make bridge`` (the command it runs without make)."""
    if shutil.which("make"):
        subprocess.run(["make", "-s", "-C", str(ROOT), "bridge", f"BRIDGE={out}", f"PY={sys.executable}"],
                       check=True, timeout=60, capture_output=True)
    else:
        build_zipapp(out)
    assert out.is_file()
    return out


def test_a_clean_venv_runs_the_bridge_from_the_zipapp(tmp_path):
    pyz = _build(tmp_path / "dist" / "waveman-robot.pyz")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=60)
    python = venv / "bin" / "python"
    # nothing but the standard library in it
    assert subprocess.run([str(python), "-c", "import numpy"], capture_output=True, timeout=30).returncode != 0
    key = tmp_path / "key"
    key.write_text("a shared key\n")
    behaviours = tmp_path / "behaviours.json"
    behaviours.write_text(json.dumps({"wave": {"action": "hello", "kind": "arm", "arm_action": "high wave"}}))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "WAVEMAN_KEY")}
    bridge = subprocess.Popen([str(python), str(pyz), "--listen", "127.0.0.1:0", "--key-file", str(key),
                               "--behaviours", str(behaviours), "--duration-s", "20"], cwd=tmp_path, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        listening = json.loads(bridge.stderr.readline())
        assert listening["event"] == "listening" and listening["signed"] is True
        host, port = listening["address"].rsplit(":", 1)
        sender = protocol.Sender((host, int(port)), b"a shared key")
        try:
            sender.gesture("wave", 0.93)
            action = json.loads(bridge.stdout.readline())
        finally:
            sender.close()
        assert (action["event"], action["action"], action["gesture"], action["confidence"]) == \
            ("action", "hello", "wave", 0.93)
        start = time.monotonic()
        bridge.terminate()  # SIGTERM: the bridge stops the robot and prints its summary
        out, err = bridge.communicate(timeout=10)
        assert time.monotonic() - start < 5
    finally:
        if bridge.poll() is None:
            bridge.kill()
            bridge.communicate()
    assert bridge.returncode == 0, err
    assert json.loads(out.splitlines()[-1])["reason"] == "shutdown"
    assert json.loads(err.splitlines()[-1]) == {"event": "summary", "accepted": 1, "actions": 1}


def test_the_zipapp_reports_bad_input_in_one_line(tmp_path):
    pyz = build_zipapp(tmp_path / "w.pyz")
    proc = subprocess.run([sys.executable, str(pyz), "--insecure", "--behaviours", str(tmp_path / "none.toml")],
                          capture_output=True, text=True, timeout=30, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"waveman robot: error: {tmp_path / 'none.toml'}: no such file"]
