"""The ``log`` backend: each executed action is one JSON line on stdout; nothing moves."""

from __future__ import annotations

from typing import Any

from .base import Backend


class LogBackend(Backend):
    name = "log"

    def report(self, record: dict[str, Any]) -> None:
        self.emit(record)
