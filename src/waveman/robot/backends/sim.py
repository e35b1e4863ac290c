"""The ``sim`` backend: a kinematic robot on the floor whose pose the actions change over time.

World frame: the robot starts at the origin facing +y; ``heading`` is counter-clockwise (left)
from +y. A turn rotates at ``yaw_rate_deg_s``, a walk moves at ``speed_mps``; ``stop`` (or lost
heartbeats) ends the motion where it is, so a push during an approach leaves the robot part
of the way.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, TextIO

from ..behaviours import Behaviour
from .base import Backend


@dataclass
class SimRobot:
    """Pose (x_m, y_m, heading_rad) and the queue of motion phases being executed."""

    x_m: float = 0.0
    y_m: float = 0.0
    heading_rad: float = 0.0
    action: str = "idle"
    #: phases of (kind "turn"|"walk", rate rad/s or m/s, duration s), the first started at phase_start
    phases: list[tuple[str, float, float]] = field(default_factory=list)
    phase_start: float = 0.0

    def advance(self, now: float) -> None:
        """Integrate the motion up to ``now``."""
        while self.phases:
            kind, rate, duration = self.phases[0]
            dt = min(max(now - self.phase_start, 0.0), duration)
            if kind == "turn":
                self.heading_rad += rate * dt
            else:
                self.x_m += -math.sin(self.heading_rad) * rate * dt
                self.y_m += math.cos(self.heading_rad) * rate * dt
            if dt < duration:  # still in this phase: keep the rest of it
                self.phases[0] = (kind, rate, duration - dt)
                self.phase_start = now
                return
            self.phases.pop(0)
            self.phase_start += dt
        if self.action in ("approach", "turn"):  # the motion is over
            self.action = "idle"

    @property
    def moving(self) -> bool:
        return bool(self.phases)

    def start(self, now: float, action: str, phases: list[tuple[str, float, float]]) -> None:
        self.advance(now)
        self.action = action
        self.phases = [p for p in phases if p[2] > 0]
        self.phase_start = now

    def state(self) -> dict[str, Any]:
        return {"x_m": round(self.x_m, 3), "y_m": round(self.y_m, 3),
                "heading_deg": round(math.degrees(self.heading_rad), 2) + 0.0, "action": self.action,
                "moving": self.moving}


class SimBackend(Backend):
    name = "sim"

    def __init__(self, out: TextIO | None = None, print_state: bool = False,
                 clock: Callable[[], float] = time.monotonic):
        super().__init__(out)
        self.robot = SimRobot()
        self.print_state = print_state
        self.clock = clock
        # the bridge acts from its receive thread while ``--state-http`` reads the state from another
        self._lock = threading.Lock()

    def act(self, behaviour: Behaviour, record: dict[str, Any]) -> None:
        with self._lock:
            self._act(behaviour, record)

    def _act(self, behaviour: Behaviour, record: dict[str, Any]) -> None:
        now = self.clock()
        yaw_rate = math.radians(behaviour.yaw_rate_deg_s)
        phases: list[tuple[str, float, float]] = []
        turn = math.radians(record.get("turn_deg", 0.0))
        if behaviour.kind in ("approach", "turn") and turn:
            phases.append(("turn", math.copysign(yaw_rate, turn), abs(turn) / yaw_rate))
        if behaviour.kind == "approach" and record.get("walk_m"):
            phases.append(("walk", behaviour.speed_mps, record["walk_m"] / behaviour.speed_mps))
        name = {"arm": behaviour.action, "stop": "stop"}.get(behaviour.kind, behaviour.kind)
        if behaviour.kind == "arm":
            # an arm action does not interrupt the walk
            self.robot.advance(now)
            self.robot.action = name
        else:
            self.robot.start(now, name, phases)

    def halt(self, reason: str) -> None:
        with self._lock:
            self.robot.start(self.clock(), "stop", [])

    def state(self) -> dict[str, Any]:
        """``{"event": "state", "x_m", "y_m", "heading_deg", "action", "moving"}`` now (what
        ``--print-state`` prints and ``--state-http`` serves)."""
        with self._lock:
            self.robot.advance(self.clock())
            return {"event": "state", **self.robot.state()}

    def report(self, record: dict[str, Any]) -> None:
        if self.print_state:
            self.emit(self.state())
