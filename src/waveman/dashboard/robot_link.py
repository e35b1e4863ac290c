"""Reading the robot bridge's state for the dashboard (read-only; the dashboard never commands the robot).

The bridge serves it when started as ``waveman robot --backend sim --state-http HOST:PORT``
(:mod:`waveman.robot.state_http`); ``waveman dashboard --robot HOST:PORT`` polls that address.
"""

from __future__ import annotations

import json
import threading
import time
import urllib.request
from typing import Callable

from ..robot.state_http import STATE_PATH

#: Seconds a state query may take before the page shows the robot as unreachable.
TIMEOUT_S = 0.5
#: Seconds after the last answered state poll at which the robot link shows as down.
STALE_S = 1.0
#: The fields of the sim backend's state (``SimBackend.state()``) the robot panel shows.
STATE_FIELDS = ("x_m", "y_m", "heading_deg", "action", "moving")


def robot_state_reader(host: str, port: int, path: str = STATE_PATH) -> Callable[[], dict]:
    """A function returning the bridge's state dict (pose, heading, current action) from
    ``http://HOST:PORT/state``; raises OSError when the bridge does not answer and ValueError
    when what answers is not a robot state (e.g. ``--robot`` names some other server)."""
    url = f"http://{f'[{host}]' if ':' in host else host}:{port}{path}"

    def read() -> dict:
        with urllib.request.urlopen(url, timeout=TIMEOUT_S) as resp:
            state = json.loads(resp.read(65536).decode("utf-8"))
        if not isinstance(state, dict) or state.get("event") != "state":
            raise ValueError(f"{url}: not a robot state (expected a JSON object with \"event\": \"state\")")
        missing = [k for k in STATE_FIELDS if k not in state]
        if missing:
            raise ValueError(f"{url}: robot state lacks {', '.join(missing)}")
        return state

    return read


class RobotLink:
    """Up/down of the robot bridge as the dashboard's state polls see it, and the age of its last answer.

    ``polled(error)`` records one poll (``error`` None when it answered); ``status()`` is the
    page's view: up while the last poll answered within ``stale_s``.
    """

    def __init__(self, stale_s: float = STALE_S, clock: Callable[[], float] = time.monotonic):
        self.stale_s, self.clock = stale_s, clock
        self._lock = threading.Lock()
        self.last_ok: float | None = None
        self.last_error: str | None = None
        self.polls = self.failures = 0

    def polled(self, error: str | None = None) -> None:
        with self._lock:
            self.polls += 1
            if error is None:
                self.last_ok, self.last_error = self.clock(), None
            else:
                self.failures += 1
                self.last_error = error

    def status(self) -> dict:
        """``state`` ("up"/"down"), ``age_s`` since the last answer (None: never), ``error``, counts."""
        with self._lock:
            age = None if self.last_ok is None else self.clock() - self.last_ok
            up = age is not None and self.last_error is None and age <= self.stale_s
            return {"state": "up" if up else "down", "age_s": age, "error": self.last_error,
                    "polls": self.polls, "failures": self.failures}
