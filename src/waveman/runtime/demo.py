"""``waveman demo``: a scripted simulated room -> serve -> UDP loopback -> robot bridge (log backend).

Everything runs in one process: the bridge listens on an ephemeral loopback port in a thread,
with a fresh random key; the recogniser streams the room, signs each accepted gesture and
sends it; the bridge verifies it and the log backend prints the robot's action. The outputs
land in ``--out``: the script, decisions.jsonl, actions.jsonl, bridge.jsonl and summary.json.
"""

from __future__ import annotations

import io
import json
import secrets
import sys
import threading
import time
from pathlib import Path
from typing import Any

from ..configio import read_toml
from ..io.sources import open_source
from ..labels import GESTURES
from ..pipeline import load_pipeline
from ..robot.backends.log import LogBackend
from ..robot.bridge import Bridge, bind
from ..robot.protocol import Sender, Verifier
from ..scene.script import load_script
from .segment import SegmentConfig
from .serve import DecisionConfig, Recogniser, run

#: Gestures at five of the paper's positions, with non-gesture motion between them.
DEMO_SCRIPT = """\
# WaveMan demo room: five gestures at different places, and motion that must not fire.
seed = 3

[radar]
preset = "mercury60"
height_m = 1.3

[[events]]
at_s = 1.0
position = "P1"
participant = "S1"
gesture = "wave"

[[events]]
at_s = 4.5
position = "P2"
participant = "S2"
gesture = "beckon"

[[events]]
at_s = 8.0
distance_m = 3.0
azimuth_deg = 10.0
posture = "standing"
participant = "S3"
motion = "walk"

[[events]]
at_s = 12.0
position = "P3"
participant = "S3"
gesture = "push"

[[events]]
at_s = 15.5
position = "P4"
participant = "S4"
gesture = "swipe_left"

[[events]]
at_s = 19.0
distance_m = 2.0
azimuth_deg = -20.0
posture = "standing"
participant = "S5"
motion = "scratch_head"

[[events]]
at_s = 22.5
position = "P5"
participant = "S5"
gesture = "swipe_right"

[[events]]
at_s = 26.0
position = "P6"
participant = "S2"
gesture = "wave"
"""


def tour_script(seed: int = 11, motions: tuple[str, ...] = ("walk", "scratch_head", "sit_down")) -> str:
    """A longer scripted room: every gesture at each of the paper's six positions (30), with a
    non-gesture motion after every third gesture (10) somewhere else in the room."""
    lines = [f"seed = {seed}", "", "[radar]", 'preset = "mercury60"', "height_m = 1.3", ""]
    t, k = 1.0, 0
    for i, pos in enumerate(("P1", "P2", "P3", "P4", "P5", "P6")):
        for j, g in enumerate(GESTURES):
            lines += ["[[events]]", f"at_s = {t:.1f}", f'position = "{pos}"',
                      f'participant = "S{1 + (i + j) % 5}"', f'gesture = "{g}"', ""]
            t += 3.5
            k += 1
            if k % 3 == 0:
                lines += ["[[events]]", f"at_s = {t:.1f}", f"distance_m = {2.0 + (k % 4) * 0.8:.1f}",
                          f"azimuth_deg = {-30 + (k * 17) % 60:.1f}", 'posture = "standing"',
                          f'participant = "S{1 + k % 5}"', f'motion = "{motions[(k // 3) % len(motions)]}"', ""]
                t += 4.0
    return "\n".join(lines)


class _Tee(io.TextIOBase):
    """Writes each line to several streams (the console and a .jsonl file)."""

    def __init__(self, *streams):
        self.streams = streams

    def write(self, text: str) -> int:
        for s in self.streams:
            s.write(text)
        return len(text)

    def flush(self) -> None:
        for s in self.streams:
            s.flush()


def score(decisions, actions: list[dict[str, Any]]) -> dict[str, Any]:
    """Per scripted event: the action executed for it; gesture accuracy and false fires.

    A gesture event is correct when exactly the robot action of its gesture was executed for a
    segment of that event; any action for a non-gesture event or for quiet is a false fire.
    """
    by_seq = {a["seq"]: a for a in actions if a.get("gesture") is not None}
    fired: dict[Any, list[str]] = {}
    false_fires = []
    for d in decisions:
        if d.seq is None or d.seq not in by_seq:
            continue
        truth = d.truth or {}
        if truth.get("gesture") is None:
            false_fires.append({"seq": d.seq, "gesture": d.label, "truth": truth})
        else:
            fired.setdefault(truth.get("event"), []).append(by_seq[d.seq]["gesture"])
    return {"fired": fired, "false_fires": false_fires}


def run_demo(out: Path, *, model: str | None = None, realtime: bool = False, script: str | None = None,
             seed: int | None = None) -> dict[str, Any]:
    if out.exists() and not out.is_dir():
        raise ValueError(f"out {out}: is a file; give a folder for the demo's files")
    out.mkdir(parents=True, exist_ok=True)
    script_path = Path(script) if script else out / "demo_room.toml"
    if not script:
        script_path.write_text(DEMO_SCRIPT)
    load_script(script_path)  # a missing or bad script is reported before the model loads
    key = secrets.token_hex(16).encode()
    pipeline = load_pipeline(model)

    console = sys.stdout
    with (out / "actions.jsonl").open("w") as actions_f, (out / "bridge.jsonl").open("w") as bridge_f, \
            (out / "decisions.jsonl").open("w") as decisions_f:
        sock = bind(("127.0.0.1", 0))
        # as fast as possible the room plays many gestures per wall-clock second
        rate = 2.0 if realtime else 50.0
        backend = LogBackend(_Tee(console, actions_f))
        bridge = Bridge(Verifier(key), backend, log=bridge_f, max_actions_per_s=rate, action_burst=max(3.0, rate))
        stop = threading.Event()
        thread = threading.Thread(target=bridge.serve, args=(sock,), kwargs={"stop": stop, "poll_s": 0.05},
                                  daemon=True)
        thread.start()
        sender = Sender(sock.getsockname()[:2], key)

        def on_decision(d) -> None:
            decisions_f.write(json.dumps(d.to_dict()) + "\n")
            truth = d.truth or {}
            what = truth.get("gesture") or truth.get("motion") or "quiet"
            verdict = f"SEND {d.label} ({d.confidence:.2f}) seq {d.seq}" if d.sent else \
                f"none ({d.reason}; model said {d.predicted} {d.confidence:.2f})"
            console.write(f"t={d.segment.detected_s:6.2f} s  segment {d.segment.start_s:6.2f}-{d.segment.end_s:6.2f} s"
                          f"  truth: {what:<13} -> {verdict}\n")
            console.flush()

        console.write(f"waveman demo: {script_path} -> serve -> udp://127.0.0.1:{sock.getsockname()[1]} "
                      f"-> robot (log backend); model {model or 'default'}\n")
        try:
            with open_source(f"sim:{script_path}", realtime=realtime, seed=seed) as src:
                recogniser = Recogniser(pipeline, src.frame_period_s, SegmentConfig(), DecisionConfig())
                result = run(src.frames_with_truth(), recogniser, sender, on_decision=on_decision)
            time.sleep(0.3)  # let the last datagrams arrive
        finally:
            stop.set()
            thread.join(2.0)
            sender.close()
            sock.close()

    actions = [a for a in bridge.actions if a.get("gesture") is not None]
    scored = score(result.decisions, actions)
    events = _script_events(script_path)
    correct = sum(1 for i, ev in enumerate(events)
                  if ev.get("gesture") and scored["fired"].get(i) == [ev["gesture"]])
    n_gestures = sum(1 for ev in events if ev.get("gesture"))
    summary = {"ok": True, "gesture_events": n_gestures, "correct": correct,
               "accuracy": round(correct / n_gestures, 4) if n_gestures else None,
               "false_fires": len(scored["false_fires"]), "actions": len(actions), **result.summary()}
    summary["event"] = "demo_summary"
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    console.write(f"\n{correct}/{n_gestures} scripted gestures executed correctly, "
                  f"{len(scored['false_fires'])} false fires; {len(actions)} robot actions. Files in {out}/\n")
    return summary


def _script_events(path: Path) -> list[dict[str, Any]]:
    events = read_toml(path).get("events", [])
    return [e for e in events if isinstance(e, dict)]


__all__ = ["DEMO_SCRIPT", "run_demo", "score", "tour_script"]
