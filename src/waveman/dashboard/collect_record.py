"""``collect --record FILE.mcap``: the frames collect streams, written in order through the ROS 2
outputs (:mod:`waveman.ros2.outputs`) with the ground truth collect knows.

A frame's truth is the fate of the repetition it belongs to:

- a frame of an accepted repetition carries the prompted gesture, in the form a ``replay:``
  source gives it: ``{"event": k, "gesture": g, "motion": None, "active": True, "position": ...}``
  (k counts the accepted repetitions from 0; a reject motion has ``gesture`` None and its name in
  ``motion``), plus ``participant`` and ``repetition``;
- a frame of a repetition that was redone or dropped carries none (unknown);
- every other frame is quiet (``"active": False``).

A frame is held until its fate is known: for :func:`hold_s` (no segment that could still
contain it is open any more), and while its repetition waits for accept or redo, for at most
``max_hold_s``; a frame held that long is written without truth.
"""

from __future__ import annotations

import threading
from collections import Counter, deque
from typing import Any

from ..labels import GESTURES

#: The truth of a frame outside every repetition.
QUIET = {"event": None, "gesture": None, "motion": None, "active": False}
#: Longest a frame waits for its repetition's accept or redo (seconds of stream).
MAX_HOLD_S = 300.0


def hold_s(segmenter: Any) -> float:
    """Stream time after which no segment of ``segmenter`` (a GestureSegmenter) can still contain a
    frame: its longest segment, pre-roll and pause hold, and two frames of margin."""
    c = segmenter.config
    return c.max_length_s + c.pre_roll_s + c.pause_hold_s + 2 * segmenter.frame_period_s


def _key(frame) -> int:
    return int(round(float(frame.timestamp) * 1e9))


class CollectRecorder:
    """``frame(frame)`` for every streamed frame, ``take(take, verdict)`` as the session's ``on_take``.

    Parameters
    ----------
    outputs
        Where frames go: an :class:`waveman.ros2.outputs.Outputs` (``frame(frame, truth)``).
    plan
        The :class:`~waveman.dashboard.collect.CollectionPlan` (participant, position name).
    hold_s
        See :func:`hold_s`.
    max_hold_s
        Longest a frame waits for accept or redo.
    """

    def __init__(self, outputs: Any, plan: Any, hold_s: float, max_hold_s: float = MAX_HOLD_S):
        if not 0 < hold_s <= max_hold_s:
            raise ValueError(f"hold_s: must be within (0, max_hold_s={max_hold_s}], got {hold_s}")
        self.outputs, self.plan = outputs, plan
        self.hold_s, self.max_hold_s = float(hold_s), float(max_hold_s)
        self._pending: deque[list] = deque()  # [frame, truth, decided], in stream order
        self._review: set[int] = set()        # frames of the repetition waiting for accept or redo
        self._now = float("-inf")
        self._lock = threading.Lock()
        self.closed = False
        self.events = 0
        #: frames written: ``labelled`` (an accepted repetition), ``quiet``, ``unknown`` (redone or
        #: dropped, or waiting for an answer at the end), ``unlabelled`` (held longer than ``max_hold_s``)
        self.counts: Counter = Counter()

    def frame(self, frame) -> None:
        with self._lock:
            if self.closed:
                return
            self._pending.append([frame, None, False])
            self._now = max(self._now, float(frame.timestamp))
            self._flush()

    def take(self, take, verdict: str) -> None:
        """A repetition's fate: ``captured``, ``accepted`` or ``discarded``."""
        with self._lock:
            keys = {_key(f) for f in take.frames}
            if verdict == "captured":
                self._review = keys
            else:
                self._review -= keys
                truth = self._truth(take) if verdict == "accepted" else None
                for entry in self._pending:
                    if _key(entry[0]) in keys:
                        entry[1], entry[2] = truth, True
                self.events += verdict == "accepted"
            self._flush()

    def _truth(self, take) -> dict:
        reject = take.gesture not in GESTURES
        return {"event": self.events, "gesture": None if reject else take.gesture,
                "motion": take.gesture if reject else None, "active": True, "position": self.plan.position_name,
                "participant": self.plan.participant, "repetition": int(take.repetition)}

    def _flush(self, final: bool = False) -> None:
        """Write the frames at the head whose fate is known (all of them when ``final``)."""
        while self._pending:
            frame, truth, decided = self._pending[0]
            if decided:
                kind = "labelled" if truth is not None else "unknown"
            else:
                age_s = self._now - float(frame.timestamp)
                if _key(frame) in self._review:
                    if age_s <= self.max_hold_s and not final:
                        return  # its repetition waits for accept or redo
                    kind = "unknown" if final else "unlabelled"
                elif age_s > self.hold_s or final:  # at the end no repetition can claim it any more
                    truth, kind = dict(QUIET), "quiet"
                else:
                    return  # a segment still open may contain it
            self._pending.popleft()
            self.counts[kind] += 1
            self.outputs.frame(frame, truth)

    def close(self) -> None:
        """Write the frames still held, once the session has ended (no repetition follows)."""
        with self._lock:
            if not self.closed:
                self.closed = True
                self._flush(final=True)

    def summary(self) -> dict:
        return {"event": "recorded_truth", "repetitions": self.events, "frames": dict(self.counts)}
