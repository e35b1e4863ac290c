"""The base of every robot backend: :class:`Backend` turns an accepted behaviour into an action
record (and the motion of each backend)."""

from __future__ import annotations

import json
import math
import sys
from typing import Any, TextIO

from ..behaviours import Behaviour, approach_plan


class Backend:
    """Executes behaviours. Subclasses override :meth:`act` and :meth:`halt`."""

    name = "base"

    def __init__(self, out: TextIO | None = None):
        self.out = out if out is not None else sys.stdout

    def emit(self, record: dict[str, Any]) -> None:
        self.out.write(json.dumps(record, ensure_ascii=False) + "\n")
        self.out.flush()

    def execute(self, behaviour: Behaviour, message: dict[str, Any]) -> dict[str, Any]:
        """Run ``behaviour`` for an accepted gesture message; returns (and reports) the action record.

        The record names the motion every backend performs: ``turn_deg`` (left > 0) and
        ``walk_m`` for approach and turn; an approach without a user position only stops.
        """
        record: dict[str, Any] = {"event": "action", "action": behaviour.action, "gesture": message.get("gesture"),
                                  "seq": message.get("seq"), "confidence": message.get("confidence")}
        if behaviour.kind == "approach":
            plan = approach_plan(behaviour, message.get("user"))
            if plan is None:
                record["skipped"] = "no user position"
            else:
                record["turn_deg"] = round(math.degrees(plan[0]), 2)
                record["walk_m"] = round(plan[1], 3)
        elif behaviour.kind == "turn":
            record["turn_deg"] = behaviour.angle_deg
        self.act(behaviour, record)
        self.report(record)
        return record

    def stop(self, reason: str) -> dict[str, Any]:
        """Stop all motion now (lost heartbeats, shutdown)."""
        record = {"event": "action", "action": "stop", "gesture": None, "seq": None, "reason": reason}
        self.halt(reason)
        self.report(record)
        return record

    def act(self, behaviour: Behaviour, record: dict[str, Any]) -> None:
        """Perform the motion described by ``record`` (see :meth:`execute`)."""

    def halt(self, reason: str) -> None:
        """Stop every motion."""

    def report(self, record: dict[str, Any]) -> None:
        """Called after each action; the log backend prints it."""

    def close(self) -> None:
        pass
