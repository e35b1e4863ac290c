"""The g1-dds backend against the fake G1 in another process, over DDS on loopback; the one
request table shared with the SDK backend; the fake's server semantics."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
import types
import urllib.request

import pytest

from tests.ros2.loopback import dds_domain  # noqa: F401 (fixture)
from waveman.robot import g1_requests as g1
from waveman.robot.behaviours import DEFAULT_BEHAVIOURS, Behaviour
from waveman.robot.bridge import Bridge
from waveman.robot.g1_fake import G1State
from waveman.robot.protocol import Sender, Verifier, encode

USER = {"x": 0.8, "y": 2.4, "z": 0.1}
TIMEOUT_S = 0.4


def _record(gesture, behaviour):
    """The action record Backend.execute builds (turn_deg / walk_m), without a backend."""
    from waveman.robot.backends import Backend

    class Capture(Backend):
        def act(self, b, record):
            self.record = dict(record)

    c = Capture(io.StringIO())
    c.execute(behaviour, {"gesture": gesture, "seq": 0, "user": USER})
    return c.record


ARM_BEHAVIOURS = [Behaviour("greet", "arm", arm_action=name) for name in sorted(g1.ARM_ACTION_IDS)]
ALL = list(DEFAULT_BEHAVIOURS.items()) + [(b.arm_action, b) for b in ARM_BEHAVIOURS]


# --- the one table -------------------------------------------------------------------------

def _fake_sdk(sent):
    """unitree_sdk2py stand-in whose client methods build parameters exactly as the SDK's do
    (g1_loco_client.py / g1_arm_action_client.py: json.dumps of these dicts)."""
    class LocoClient:
        def SetTimeout(self, t): pass
        def Init(self): pass
        def SetVelocity(self, vx, vy, omega, duration=1.0):
            sent.append(("sport", 7105, json.dumps({"velocity": [vx, vy, omega], "duration": duration})))
            return 0
        def StopMove(self):
            return self.SetVelocity(0., 0., 0.)

    class G1ArmActionClient:
        def SetTimeout(self, t): pass
        def Init(self): pass
        def ExecuteAction(self, action_id):
            sent.append(("arm", 7106, json.dumps({"data": action_id})))
            return 0

    channel = types.SimpleNamespace(ChannelFactoryInitialize=lambda *a: None)
    arm = types.SimpleNamespace(G1ArmActionClient=G1ArmActionClient, action_map={"high wave": 26})
    loco = types.SimpleNamespace(LocoClient=LocoClient)
    mods = {"unitree_sdk2py": types.ModuleType("unitree_sdk2py"), "unitree_sdk2py.core": types.ModuleType("c"),
            "unitree_sdk2py.core.channel": channel, "unitree_sdk2py.g1": types.ModuleType("g1"),
            "unitree_sdk2py.g1.arm": types.SimpleNamespace(g1_arm_action_client=arm),
            "unitree_sdk2py.g1.arm.g1_arm_action_client": arm, "unitree_sdk2py.g1.loco": types.ModuleType("l"),
            "unitree_sdk2py.g1.loco.g1_loco_client": loco}
    return mods


def test_sdk_backend_sends_the_table_requests(monkeypatch):
    """Through the SDK's own client methods, the unitree backend sends, for every behaviour and
    every arm action, exactly the (service, API id, parameter) of the table g1-dds writes."""
    sent = []
    for name, mod in _fake_sdk(sent).items():
        monkeypatch.setitem(sys.modules, name, mod)
    from waveman.robot.backends.unitree import UnitreeBackend

    backend = UnitreeBackend(io.StringIO())
    for gesture, behaviour in ALL:
        sent.clear()
        record = _record(gesture, behaviour)
        backend.act(behaviour, record)
        assert sent == [(r.service, r.api_id, r.parameter) for r in g1.behaviour_requests(behaviour, record)], gesture
        assert len(sent) == 1
    sent.clear()
    backend.halt("test")
    assert sent == [("sport", 7105, '{"velocity": [0.0, 0.0, 0.0], "duration": 1.0}')]  # the SDK's StopMove()


def test_table_motion_numbers():
    """Turn 30 deg at 30 deg/s: omega 0.523599 rad/s for 1 s; approach the user at (0.8, 2.4) m
    stopping 1 m short: 0.3 m/s along the bearing, for (|p| - 1) / 0.3 s."""
    turn = g1.behaviour_requests(DEFAULT_BEHAVIOURS["swipe_left"], _record("swipe_left", DEFAULT_BEHAVIOURS["swipe_left"]))
    assert turn[0].params() == {"velocity": [0.0, 0.0, 0.523599], "duration": 1.0}
    right = g1.behaviour_requests(DEFAULT_BEHAVIOURS["swipe_right"], _record("x", DEFAULT_BEHAVIOURS["swipe_right"]))
    assert right[0].params()["velocity"][2] == pytest.approx(-0.523599)
    (walk,) = g1.behaviour_requests(DEFAULT_BEHAVIOURS["beckon"], _record("beckon", DEFAULT_BEHAVIOURS["beckon"]))
    vx, vy, w = walk.params()["velocity"]
    dist = (0.8 ** 2 + 2.4 ** 2) ** 0.5
    assert (vx ** 2 + vy ** 2) ** 0.5 == pytest.approx(0.3, abs=1e-5) and w == 0.0
    # user to the right: vy < 0 (y is left); the record keeps the bearing to 0.01 deg (tan' ~ 1.1 here)
    assert vy / vx == pytest.approx(-0.8 / 2.4, abs=3e-4)
    assert walk.params()["duration"] == pytest.approx((dist - 1.0) / 0.3, abs=0.02)  # walk_m is rounded to mm
    with pytest.raises(ValueError, match="arm_action 'moonwalk'"):
        g1.behaviour_requests(Behaviour("x", "arm", arm_action="moonwalk"), {})


def test_fake_server_semantics():
    s = G1State()
    assert s.handle("sport", 1, "{}") == (0, "1.0.0.0") and s.handle("arm", 1, "{}") == (0, "1.0.0.14")
    assert s.handle("sport", 7999, "{}")[0] == 3203                       # API not implemented
    assert s.handle("arm", 7105, '{"velocity": [0, 0, 0], "duration": 1}')[0] == 3203  # not an arm API
    assert s.handle("sport", 7105, '{"velocity": [1, 2], "duration": 1}')[0] == 3204
    assert s.handle("sport", 7105, "not json")[0] == 3204
    assert s.handle("arm", 7106, '{"data": 1000}')[0] == 3204                # no such action
    assert s.handle("sport", 7101, '{"data": 706}') == (0, "") and s.fsm_id == 706
    assert s.handle("sport", 7001, "{}") == (0, '{"data": 706}')
    assert s.handle("arm", 7106, '{"data": 26}') == (0, "") and s.last_arm_action == 26
    assert s.handle("sport", 7105, '{"velocity": [0.1, 0, 0.2], "duration": 2.5}') == (0, "")
    assert s.velocity == [0.1, 0.0, 0.2] and s.duration_s == 2.5


def test_domain_id_out_of_range(capsys):
    from waveman.robot.backends.g1_dds import check_domain_id
    from waveman.robot.cli import main

    assert check_domain_id(0) == 0 and check_domain_id(232) == 232
    for bad in (-1, 233, 1000, True, "3"):
        with pytest.raises(ValueError, match="out of range"):
            check_domain_id(bad)
    rc = main(["--backend", "g1-dds", "--domain", "233", "--insecure", "--listen", "127.0.0.1:0"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "waveman robot: error: --domain 233: out of range" in err


# --- over DDS, against the fake in another process ------------------------------------------

class Fake:
    """``python -m waveman.robot.g1_fake --dds`` in a subprocess; its request lines."""

    def __init__(self, domain, *args, duration_s=20):
        self.proc = subprocess.Popen([sys.executable, "-m", "waveman.robot.g1_fake", "--dds", "--domain", str(domain),
                                      "--duration-s", str(duration_s), *args], stdout=subprocess.PIPE, text=True)
        ready = json.loads(self.proc.stdout.readline())
        assert ready["event"] == "ready"

    def close(self):
        self.proc.terminate()
        out, _ = self.proc.communicate(timeout=10)
        return [json.loads(line) for line in out.splitlines()]


@pytest.fixture
def backend_and_fake(dds_domain):
    from waveman.robot.backends.g1_dds import G1DdsBackend

    made = []

    def make(*args):
        fake = Fake(dds_domain, *args)
        out = io.StringIO()
        backend = G1DdsBackend(out, domain_id=dds_domain, timeout_s=TIMEOUT_S, discovery_s=5.0)
        made.append((fake, backend))
        return fake, backend, out

    yield make
    for fake, backend in made:
        backend.close()
        if fake.proc.poll() is None:
            fake.close()


def _lines(out):
    return [json.loads(line) for line in out.getvalue().splitlines()]


def test_each_behaviour_reaches_the_fake_with_its_api_id_and_parameters(backend_and_fake):
    fake, backend, out = backend_and_fake()
    expected = []
    for gesture, behaviour in ALL:
        record = backend.execute(behaviour, {"gesture": gesture, "seq": 0, "user": USER})
        reqs = g1.behaviour_requests(behaviour, record)
        expected += [(r.service, r.api_id, r.parameter) for r in reqs]
        assert [c["code"] for c in record["g1"]] == [0] * len(reqs), gesture
    seen = [r for r in fake.close() if r["event"] == "request"]
    assert [(r["service"], r["api_id"], r["parameter"]) for r in seen] == expected
    assert len(seen) == len(ALL)
    # the fake's state follows: the last arm action sent, the approach's walking velocity
    arm = [r for r in seen if r["service"] == "arm"]
    assert arm[-1]["state"]["last_arm_action"] == json.loads(arm[-1]["parameter"])["data"]
    walk = [r for r in seen if r["state"]["duration_s"] > 1.5][0]
    assert walk["state"]["velocity"][0] == pytest.approx(0.3 * 2.4 / (0.8 ** 2 + 2.4 ** 2) ** 0.5, abs=1e-5)
    assert backend.state()["counts"]["ok"] == len(ALL) and not backend.halted


def test_a_stalled_g1_times_out_halts_the_queue_and_is_reported(backend_and_fake):
    fake, backend, out = backend_and_fake("--stall")
    bridge = Bridge(Verifier(None, insecure=True), backend, max_actions_per_s=100, action_burst=100,
                    log=io.StringIO())
    sender = Sender(("127.0.0.1", 9), None, insecure=True)
    try:
        t0 = time.monotonic()
        first = bridge.handle(encode(sender.message("gesture", gesture="wave", confidence=0.9)))
        took = time.monotonic() - t0
        second = bridge.handle(encode(sender.message("gesture", gesture="push", confidence=0.9)))
    finally:
        sender.close()
    assert first["g1"] == [{"service": "arm", "api_id": 7106, "code": 3104}]
    assert TIMEOUT_S <= took < TIMEOUT_S + 1.0
    assert second["skipped"] == "g1 not answering (halted)" and "g1" not in second
    events = [r["event"] for r in _lines(out)]
    assert events[:2] == ["g1_timeout", "g1_halted"]
    state = backend.state()
    assert state["halted"] and state["counts"]["timeout"] == 2 and state["counts"]["skipped"] == 1  # + the probe
    assert state["last_error"]["code"] == 3104
    from waveman.robot.state_http import StateServer

    with StateServer(backend.state) as server:  # what waveman dashboard --robot reads
        with urllib.request.urlopen(server.url, timeout=5) as resp:
            served = json.load(resp)
    assert served["halted"] is True and served["last_error"]["code"] == 3104
    # the fake saw the arm request and the version probe, and answered neither
    seen = [r for r in fake.close() if r["event"] == "request"]
    assert [(r["api_id"], r["answered"]) for r in seen] == [(7106, False), (1, False)]


def test_a_g1_answering_again_resumes_the_queue(backend_and_fake):
    fake, backend, out = backend_and_fake("--stall", "--fail-api", "7106")  # the arm stalls, loco answers
    rec = backend.execute(DEFAULT_BEHAVIOURS["wave"], {"gesture": "wave"})
    assert rec["g1"][0]["code"] == 3104 and backend.halted
    rec = backend.execute(DEFAULT_BEHAVIOURS["swipe_left"], {"gesture": "swipe_left"})
    assert rec["g1"] == [{"service": "sport", "api_id": 7105, "code": 0}] and not backend.halted
    assert [r["event"] for r in _lines(out)].count("g1_resumed") == 1


def test_a_failing_g1s_error_code_reaches_the_log(backend_and_fake):
    fake, backend, out = backend_and_fake("--fail-code", "3202")
    rec = backend.execute(DEFAULT_BEHAVIOURS["swipe_right"], {"gesture": "swipe_right"})
    assert rec["g1"] == [{"service": "sport", "api_id": 7105, "code": 3202}]
    errors = [r for r in _lines(out) if r["event"] == "g1_error"]
    assert len(errors) == 1 and errors[0]["code"] == 3202 and errors[0]["error"] == "server internal"
    assert errors[0]["parameter"] == g1.behaviour_requests(DEFAULT_BEHAVIOURS["swipe_right"], rec)[0].parameter
    assert backend.state()["counts"]["error"] == 1 and not backend.halted  # an answer, even an error, is no stall


def test_malformed_samples_and_unknown_ids_are_counted_and_dropped(backend_and_fake):
    fake, backend, out = backend_and_fake("--noise")
    n = 3
    for _ in range(n):
        rec = backend.execute(DEFAULT_BEHAVIOURS["wave"], {"gesture": "wave"})
        assert rec["g1"][0]["code"] == 0  # the real answer still gets through
    counts = backend.state()["counts"]
    assert counts["malformed"] == n and counts["unknown_id"] == n and counts["ok"] == n
    dropped = [r for r in _lines(out) if r["event"] == "g1_dropped"]
    assert {r["reason"] for r in dropped} == {"malformed", "unknown_id"}


def test_robot_sim_cli_refuses_bad_arguments(capsys):
    from waveman.robot.g1_fake import main

    for argv, msg in ((["--domain", "1"], "--dds"), (["--dds", "--domain", "300"], "out of range"),
                      (["--dds", "--stall", "--fail-code", "3202"], "choose one"),
                      (["--dds", "--fail-api", "7106"], "needs --fail-code or --stall")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("waveman robot-sim: error:") and msg in err and err.count("\n") == 1
