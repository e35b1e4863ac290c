"""Robot bridge: only fresh, signed, known gestures move the robot; rate limit; heartbeat watchdog."""

from __future__ import annotations

import io
import json
import math
import os
import socket
import subprocess
import sys
import time
import types

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from waveman.robot.config import ConfigError
from waveman.robot.backends import Backend, create_backend
from waveman.robot.backends.sim import SimBackend
from waveman.robot.behaviours import DEFAULT_BEHAVIOURS, Behaviour, approach_plan, load_behaviours
from waveman.robot.bridge import Bridge
from waveman.robot.protocol import Sender, Verifier, encode, sign

KEY = b"k3y"


class Clock:
    def __init__(self, t=1_765_630_000.0):
        self.t = t

    def __call__(self):
        return self.t


class Recorder(Backend):
    """Counts motions: what a robot would have done."""

    name = "recorder"

    def __init__(self):
        super().__init__(io.StringIO())
        self.moves: list[str] = []
        self.stops: list[str] = []

    def act(self, behaviour, record):
        self.moves.append(behaviour.action)

    def halt(self, reason):
        self.stops.append(reason)


def make_bridge(**kw):
    wall, mono = Clock(), Clock(100.0)
    backend = Recorder()
    log = io.StringIO()
    bridge = Bridge(Verifier(KEY, clock=wall), backend, log=log, monotonic=mono, **kw)
    return bridge, backend, log, wall, mono


def msg(seq, t, gesture="wave", **kw):
    m = {"v": 1, "type": "gesture", "seq": seq, "t": t, "gesture": gesture, "confidence": 0.9, **kw}
    return m


def log_lines(log):
    return [json.loads(line) for line in log.getvalue().splitlines()]


def test_default_behaviours_follow_the_issue():
    d = DEFAULT_BEHAVIOURS
    assert (d["wave"].action, d["wave"].arm_action) == ("greet", "high wave")
    assert (d["beckon"].action, d["beckon"].stop_distance_m) == ("approach", 1.0)
    assert d["push"].action == "stop"
    assert (d["swipe_left"].angle_deg, d["swipe_right"].angle_deg) == (30.0, -30.0)


def test_attacks_never_move_the_robot():
    bridge, robot, log, wall, _ = make_bridge()
    good = sign(msg(5, wall.t), KEY)
    attacks = {
        "unsigned": encode(msg(6, wall.t)),
        "forged": encode(sign(msg(7, wall.t), b"guess")),
        "tampered": encode({**sign(msg(8, wall.t), KEY), "gesture": "beckon"}),
        "stale": encode(sign(msg(9, wall.t - 3.0), KEY)),
        "future": encode(sign(msg(10, wall.t + 3.0), KEY)),
        "oversize": json.dumps({**good, "pad": "x" * 5000}).encode(),
        "malformed": b'{"v":1,"type":"gesture",',
        "unknown_version": encode(sign({**msg(11, wall.t), "v": 7}, KEY)),
        "unknown_gesture": encode(sign(msg(12, wall.t, gesture="jump"), KEY)),
    }
    for data in attacks.values():
        bridge.handle(data, ("10.0.0.66", 4444))
    assert robot.moves == []
    reasons = [r["reason"] for r in log_lines(log) if r["event"] == "reject"]
    assert reasons == ["missing_signature", "bad_signature", "bad_signature", "stale", "stale", "oversize",
                       "malformed", "unknown_version", "unknown_gesture"]
    assert all(r["from"] == "10.0.0.66:4444" for r in log_lines(log) if r["event"] == "reject")
    # the genuine one works, and its replay does not
    assert bridge.handle(encode(good))["action"] == "greet"
    bridge.handle(encode(good))
    assert robot.moves == ["greet"]
    assert log_lines(log)[-1]["reason"] == "replayed"


def test_every_gesture_maps_to_its_action():
    bridge, robot, _, wall, mono = make_bridge(max_actions_per_s=100, action_burst=100)
    for i, g in enumerate(("wave", "beckon", "push", "swipe_left", "swipe_right")):
        bridge.handle(encode(sign(msg(i, wall.t, gesture=g, user={"x": 1.0, "y": 2.0}), KEY)))
    assert robot.moves == ["greet", "approach", "stop", "turn_left", "turn_right"]
    approach = bridge.actions[1]
    assert approach["walk_m"] == pytest.approx(math.hypot(1, 2) - 1.0, abs=1e-3)
    assert approach["turn_deg"] == pytest.approx(-math.degrees(math.atan2(1, 2)), abs=0.01)  # user is to the right


def test_rate_limit_of_actions():
    bridge, robot, log, wall, mono = make_bridge(max_actions_per_s=2.0, action_burst=3.0)
    for i in range(10):  # ten genuine gestures within one instant
        bridge.handle(encode(sign(msg(i, wall.t), KEY)))
    assert len(robot.moves) == 3
    assert sum(r.get("reason") == "rate_limited" for r in log_lines(log)) == 7
    mono.t += 1.0  # two tokens later
    for i in range(10, 13):
        bridge.handle(encode(sign(msg(i, wall.t), KEY)))
    assert len(robot.moves) == 5


def test_datagram_flood_is_dropped_before_parsing_and_log_is_throttled():
    bridge, robot, log, wall, mono = make_bridge(max_datagrams_per_s=50, max_log_lines_per_s=5)
    for _ in range(1000):
        bridge.handle(b"garbage")
    assert bridge.counts["malformed"] == 50 and bridge.counts["rate_limited"] == 950
    assert len(log.getvalue().splitlines()) == 5  # the rest only counted
    mono.t += 1.0
    bridge.handle(b"garbage")
    assert log_lines(log)[-1]["suppressed_before"] == 995


def test_watchdog_stops_robot_when_heartbeats_stop():
    bridge, robot, log, wall, mono = make_bridge()
    beat = lambda seq: bridge.handle(encode(sign({"v": 1, "type": "heartbeat", "seq": seq, "t": wall.t}, KEY)))
    beat(0)
    bridge.handle(encode(sign(msg(1, wall.t, gesture="beckon", user={"x": 0.0, "y": 3.0}), KEY)))
    for k in range(2, 6):  # heartbeats each second: no stop
        mono.t += 1.0; wall.t += 1.0
        beat(k)
        bridge.tick()
    assert robot.stops == []
    mono.t += 1.9
    assert bridge.tick() is None
    mono.t += 0.2  # 2.1 s of silence
    assert bridge.tick()["reason"] == "heartbeat_lost"
    assert robot.stops == ["heartbeat_lost"]
    mono.t += 5
    bridge.tick()
    assert robot.stops == ["heartbeat_lost"]  # once per loss
    assert any(r["event"] == "watchdog" for r in log_lines(log))


def test_forged_heartbeats_do_not_keep_the_link_alive():
    bridge, robot, log, wall, mono = make_bridge()
    bridge.handle(encode(sign({"v": 1, "type": "heartbeat", "seq": 0, "t": wall.t}, KEY)))
    for k in range(1, 5):
        mono.t += 0.9; wall.t += 0.9
        bridge.handle(encode(sign({"v": 1, "type": "heartbeat", "seq": k, "t": wall.t}, b"attacker")))
    assert robot.stops == ["heartbeat_lost"]


def test_behaviours_toml(tmp_path):
    f = tmp_path / "map.toml"
    f.write_text('[wave]\naction = "clap"\nkind = "arm"\narm_action = "clap"\n\n[push]\naction = "x"\nkind = "ignore"\n')
    b = load_behaviours(f)
    assert b["wave"] == Behaviour("clap", "arm", arm_action="clap")
    assert b["beckon"] == DEFAULT_BEHAVIOURS["beckon"]
    bridge, robot, log, wall, _ = make_bridge()
    bridge.behaviours = b
    assert bridge.handle(encode(sign(msg(1, wall.t, gesture="push"), KEY)))["event"] == "ignored"
    assert robot.moves == []


@pytest.mark.parametrize("text, key", [('[jump]\naction = "a"\nkind = "arm"\n', "jump"),
                                       ('[wave]\naction = "a"\nkind = "dance"\n', "wave.kind"),
                                       ('[wave]\naction = "a"\nkind = "arm"\nspeed = 1\n', "wave.speed"),
                                       ('[beckon]\naction = "a"\nkind = "approach"\nspeed_mps = -1.0\n', "speed_mps")])
def test_behaviours_toml_errors_name_the_key(tmp_path, text, key):
    f = tmp_path / "map.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=key):
        load_behaviours(f)


def test_approach_plan_from_polar_user_position():
    b = DEFAULT_BEHAVIOURS["beckon"]
    turn, walk = approach_plan(b, {"range_m": 3.0, "azimuth_deg": 30.0, "elevation_deg": 0.0})
    assert math.degrees(turn) == pytest.approx(-30.0) and walk == pytest.approx(2.0)
    assert approach_plan(b, {"range_m": 0.5, "azimuth_deg": 0.0})[1] == 0.0  # already close: do not walk
    assert approach_plan(b, None) is None


def test_sim_backend_kinematics():
    clock = Clock(0.0)
    out = io.StringIO()
    sim = SimBackend(out, print_state=True, clock=clock)
    b = DEFAULT_BEHAVIOURS
    sim.execute(b["swipe_left"], {"gesture": "swipe_left", "seq": 1})
    clock.t = 10.0
    assert sim.state()["heading_deg"] == pytest.approx(30.0)
    # user straight ahead 3 m: walk 2 m along the new heading at 0.3 m/s
    sim.execute(b["beckon"], {"gesture": "beckon", "seq": 2, "user": {"x": 0.0, "y": 3.0}})
    clock.t += 1.0
    s = sim.state()
    assert s["moving"] and math.hypot(s["x_m"], s["y_m"]) == pytest.approx(0.3, abs=1e-3)
    sim.execute(b["push"], {"gesture": "push", "seq": 3})  # stop part way
    clock.t += 20.0
    s = sim.state()
    assert not s["moving"] and s["action"] == "stop"
    assert s["x_m"] == pytest.approx(-0.3 * math.sin(math.radians(30)), abs=1e-3)
    assert s["y_m"] == pytest.approx(0.3 * math.cos(math.radians(30)), abs=1e-3)
    states = [json.loads(line) for line in out.getvalue().splitlines()]
    assert [st["event"] for st in states] == ["state"] * 3


def test_unitree_backend_without_sdk_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "unitree_sdk2py", None)
    with pytest.raises(RuntimeError, match="unitree_sdk2_python"):
        create_backend("unitree")


def test_unitree_backend_calls_the_sdk(monkeypatch):
    calls = []

    class Client:
        def __init__(self):
            calls.append((type(self).__name__, "init"))

        def __getattr__(self, name):
            return lambda *a: calls.append((type(self).__name__, name, *a))

    class LocoClient(Client):
        pass

    class G1ArmActionClient(Client):
        pass

    mods = {"unitree_sdk2py": types.ModuleType("unitree_sdk2py"),
            "unitree_sdk2py.core": types.ModuleType("unitree_sdk2py.core"),
            "unitree_sdk2py.core.channel": types.ModuleType("unitree_sdk2py.core.channel"),
            "unitree_sdk2py.g1": types.ModuleType("unitree_sdk2py.g1"),
            "unitree_sdk2py.g1.loco": types.ModuleType("unitree_sdk2py.g1.loco"),
            "unitree_sdk2py.g1.loco.g1_loco_client": types.ModuleType("unitree_sdk2py.g1.loco.g1_loco_client"),
            "unitree_sdk2py.g1.arm": types.ModuleType("unitree_sdk2py.g1.arm"),
            "unitree_sdk2py.g1.arm.g1_arm_action_client": types.ModuleType("unitree_sdk2py.g1.arm.g1_arm_action_client")}
    mods["unitree_sdk2py.core.channel"].ChannelFactoryInitialize = lambda *a: calls.append(("dds", *a))
    mods["unitree_sdk2py.g1.loco.g1_loco_client"].LocoClient = LocoClient
    arm = mods["unitree_sdk2py.g1.arm.g1_arm_action_client"]
    arm.G1ArmActionClient = G1ArmActionClient
    arm.action_map = {"high wave": 26, "clap": 17}
    mods["unitree_sdk2py.g1.arm"].g1_arm_action_client = arm
    for name, m in mods.items():
        monkeypatch.setitem(sys.modules, name, m)
    backend = create_backend("unitree", network_interface="eth0", out=io.StringIO())
    assert ("dds", 0, "eth0") in calls
    calls.clear()
    b = DEFAULT_BEHAVIOURS
    backend.execute(b["wave"], {"gesture": "wave"})
    backend.execute(b["swipe_right"], {"gesture": "swipe_right"})
    backend.execute(b["beckon"], {"gesture": "beckon", "user": {"x": -2.0, "y": 0.0}})  # 2 m to the left
    backend.execute(b["push"], {"gesture": "push"})
    assert calls[0] == ("G1ArmActionClient", "ExecuteAction", 26)
    _, name, vx, vy, omega, duration = calls[1]
    assert name == "SetVelocity" and (vx, vy) == (0.0, 0.0) and omega < 0
    assert omega * duration == pytest.approx(-math.radians(30))
    _, name, vx, vy, omega, duration = calls[2]
    assert vx == pytest.approx(0.0, abs=1e-9) and vy == pytest.approx(0.3) and duration == pytest.approx(1.0 / 0.3)
    assert calls[3] == ("LocoClient", "StopMove")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.binary(max_size=5000),
                 st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=20),
                              lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=10), c, max_size=6),
                              max_leaves=30).map(lambda o: json.dumps(o).encode())))
def test_fuzz_receiver_random_datagrams(data):
    bridge, robot, log, wall, mono = make_bridge(max_datagrams_per_s=1e9)
    rec = bridge.handle(data, ("1.2.3.4", 5))
    assert rec["event"] == "reject" and isinstance(rec["reason"], str)
    assert robot.moves == []


SIGNED = encode(sign({"v": 1, "type": "gesture", "seq": 3, "t": 1_765_630_000.0, "gesture": "push",
                      "confidence": 0.9, "user": {"x": 0.1, "y": 2.0}}, KEY))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, len(SIGNED) - 1), st.integers(0, 255)), min_size=1, max_size=8))
def test_fuzz_receiver_mutated_signed_datagram(flips):
    data = bytearray(SIGNED)
    for pos, val in flips:
        data[pos] = val
    bridge, robot, log, wall, mono = make_bridge(max_datagrams_per_s=1e9)
    rec = bridge.handle(bytes(data))
    if bytes(data) != SIGNED:
        # a flip that leaves the parsed object identical (e.g. inside whitespace) is not a forgery
        parsed_same = False
        try:
            parsed_same = json.loads(bytes(data)) == json.loads(SIGNED)
        except ValueError:
            pass
        assert rec["event"] == "reject" or parsed_same
    else:
        assert rec["event"] == "action"


def test_robot_package_imports_no_numpy_or_torch():
    code = ("import sys; import waveman.robot.cli, waveman.robot.bridge, waveman.robot.protocol, "
            "waveman.robot.backends.log, waveman.robot.backends.sim, waveman.robot.backends.unitree, "
            "waveman.robot.state_http; "
            "bad = [m for m in ('numpy', 'torch', 'scipy', 'h5py', 'waveman.pipeline', 'waveman.features', "
            "'waveman.radar', 'waveman.scene') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_cli_over_udp_loopback(tmp_path):
    """`python -m waveman.robot` in a subprocess: a signed gesture acts, a forged one is logged."""
    key_file = tmp_path / "key"
    key_file.write_text("loopback-secret\n")
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    env = {**os.environ, "WAVEMAN_KEY": ""}
    env.pop("WAVEMAN_KEY")
    proc = subprocess.Popen([sys.executable, "-m", "waveman.robot", "--listen", f"127.0.0.1:{port}",
                             "--key-file", str(key_file), "--backend", "log", "--duration-s", "6"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stderr.readline()
        assert json.loads(line)["event"] == "listening"
        sender = Sender(("127.0.0.1", port), b"loopback-secret")
        sender.heartbeat()
        sender.gesture("swipe_left", 0.93)
        forger = Sender(("127.0.0.1", port), b"wrong")
        forger.seq = 100
        forger.gesture("beckon", 0.99, {"x": 0.0, "y": 2.0})
        time.sleep(0.5)
        proc.terminate()
        out, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    actions = [json.loads(line) for line in out.splitlines()]
    assert actions[0] == {"event": "action", "action": "turn_left", "gesture": "swipe_left", "seq": 1,
                          "confidence": 0.93, "turn_deg": 30.0}
    assert actions[-1]["action"] == "stop" and actions[-1]["reason"] == "shutdown"
    assert len(actions) == 2
    events = [json.loads(line) for line in err.splitlines()]
    assert {"reject": "bad_signature"}.items() <= {e["event"]: e.get("reason") for e in events}.items()
    assert events[-1]["event"] == "summary" and events[-1]["actions"] == 1


def test_cli_refuses_to_run_without_key_or_insecure(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "WAVEMAN_KEY"}
    r = subprocess.run([sys.executable, "-m", "waveman.robot", "--listen", "127.0.0.1:0", "--duration-s", "0.1"],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 2 and "insecure" in r.stderr
