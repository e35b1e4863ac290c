"""The online loop (paper Section IV-A): frames -> segment -> Pipeline -> rejection -> signed UDP.

A segment becomes a command only if it is not over-long, the pipeline finds it usable and
answers one of its gesture classes (not ``"none"``, the reject class), its confidence reaches the threshold, and
the same gesture was not sent within the cooldown. Every segment yields one :class:`Decision`,
sent or not, with the reason. Heartbeats go out once per second while the loop is alive, so
the robot stops if this process or its radar stalls.
"""

from __future__ import annotations

import json
import math
import random
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator, TextIO

from ..configio import ConfigError
from ..labels import GESTURES, NONE
from ..radar.pointcloud import PointCloud
from .segment import GestureSegmenter, Segment, SegmentConfig


@dataclass(frozen=True)
class DecisionConfig:
    """Rejection after the classifier: threshold on the confidence and a per-gesture cooldown."""

    confidence_threshold: float = 0.5
    cooldown_s: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.confidence_threshold <= 1.0:
            raise ConfigError(f"confidence_threshold: must be within [0, 1], got {self.confidence_threshold}")
        if not (math.isfinite(self.cooldown_s) and self.cooldown_s >= 0):
            raise ConfigError(f"cooldown_s: must be >= 0, got {self.cooldown_s}")


@dataclass
class Decision:
    """What the runtime made of one segment."""

    label: str                      # the gesture sent, or "none"
    confidence: float
    sent: bool                      # a command (sent when the loop has a sender)
    reason: str                     # "sent", "too_long", "unusable: ...", "reject class", "low confidence", "cooldown"
    segment: Segment
    predicted: str = NONE           # the classifier's own answer (before threshold and cooldown)
    user: dict[str, float] | None = None
    seq: int | None = None
    processing_s: float = 0.0       # segment complete (closing frame received) -> datagram sent
    processing_cpu_s: float = 0.0   # CPU time of this thread over the same span (no waiting for cores)
    truth: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        out = {"event": "decision", "t_s": round(self.segment.detected_s, 3), "label": self.label,
               "confidence": round(self.confidence, 4), "predicted": self.predicted, "sent": self.sent,
               "reason": self.reason, "seq": self.seq, "user": self.user,
               "processing_ms": round(self.processing_s * 1e3, 3), "segment": self.segment.summary()}
        if self.truth is not None:
            out["truth"] = self.truth
        return out


class Recogniser:
    """Segmenter + pipeline + rejection; :meth:`push` returns the decisions a frame completes."""

    def __init__(self, pipeline, frame_period_s: float, segment_config: SegmentConfig | None = None,
                 config: DecisionConfig | None = None, adapter=None):
        self.pipeline = pipeline
        #: answers segments with their session's statistics (``--adapt online``,
        #: :class:`waveman.runtime.adapt.OnlineAdapter`); None: the pipeline alone
        self.adapter = adapter
        self.segmenter = GestureSegmenter(segment_config, frame_period_s)
        self.config = config or DecisionConfig()
        #: What may be sent: the bundle's gesture classes (the robot maps the ones it knows and
        #: rejects the others by name, robot.protocol).
        self.commands = frozenset(getattr(pipeline, "labels", GESTURES))
        self._last_sent: dict[str, float] = {}

    def decide(self, segment: Segment) -> Decision:
        if segment.reason == "too_long":
            return Decision(NONE, 0.0, False, "too_long", segment)
        p = (self.adapter or self.pipeline).predict(segment.frames)
        user = None
        if getattr(p, "user", None) is not None:
            user = {k: round(float(v), 3) for k, v in p.user.to_dict().items()}
        d = Decision(NONE, float(p.confidence), False, "", segment, predicted=p.label, user=user)
        if not p.usable:
            d.reason = f"unusable: {p.reason}"
        elif p.label == NONE or p.label not in self.commands:
            d.reason = p.reason or "reject class"
        elif p.confidence < self.config.confidence_threshold:
            d.reason = "low confidence"
        elif segment.detected_s - self._last_sent.get(p.label, -math.inf) < self.config.cooldown_s:
            d.reason = "cooldown"
        else:
            d.label, d.reason, d.sent = p.label, "sent", True
            self._last_sent[p.label] = segment.detected_s
        return d

    def push(self, frame: PointCloud) -> list[Decision]:
        return [self.decide(s) for s in self.segmenter.push(frame)]

    def flush(self) -> list[Decision]:
        return [self.decide(s) for s in self.segmenter.flush()]


class Heartbeat:
    """Sends a heartbeat each ``period_s`` from a thread, while the main loop shows progress."""

    def __init__(self, sender, period_s: float = 1.0, stall_s: float = 2.0, lock: threading.Lock | None = None):
        self.sender, self.period_s, self.stall_s = sender, period_s, stall_s
        self.lock = lock or threading.Lock()
        self.alive = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="waveman-heartbeat", daemon=True)
        self.sent = 0

    def start(self) -> "Heartbeat":
        self._beat()
        self._thread.start()
        return self

    def progress(self) -> None:
        self.alive = time.monotonic()

    def _beat(self) -> None:
        with self.lock:
            try:
                self.sender.heartbeat()
                self.sent += 1
            except OSError:  # nobody listening yet: UDP gives ICMP errors, try again next period
                pass

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            if time.monotonic() - self.alive <= self.stall_s:
                self._beat()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2 * self.period_s)


@dataclass
class ServeResult:
    decisions: list[Decision] = field(default_factory=list)
    frames: int = 0
    wall_s: float = 0.0
    cpu_s: float = 0.0
    heartbeats: int = 0
    stream_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        reasons = Counter(d.reason for d in self.decisions)
        proc = sorted(d.processing_s for d in self.decisions if d.sent)
        return {"event": "summary", "frames": self.frames, "segments": len(self.decisions),
                "sent": sum(d.sent for d in self.decisions), "reasons": dict(reasons),
                "heartbeats": self.heartbeats, "wall_s": round(self.wall_s, 3), "stream_s": round(self.stream_s, 3),
                "cpu_share": round(self.cpu_s / self.wall_s, 4) if self.wall_s > 0 else None,
                "processing_ms_p50": round(_quantile(proc, 0.5) * 1e3, 3) if proc else None}


def _quantile(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return math.nan
    k = (len(sorted_values) - 1) * q
    lo, hi = math.floor(k), math.ceil(k)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (k - lo)


def _segment_truth(segment: Segment, truths: dict[float, dict | None]) -> dict[str, Any] | None:
    """The ground-truth event most of the segment's active frames belong to (sim/replay sources)."""
    seen = [truths.get(f.timestamp) for f in segment.frames]
    if not any(t is not None for t in seen):
        return None
    active = [t for t in seen if t and t.get("active")]
    if not active:
        return {"event": None, "gesture": None, "motion": None, "active": False}
    events = Counter(t.get("event") for t in active)
    ev = events.most_common(1)[0][0]
    t = next(t for t in active if t.get("event") == ev)
    return {"event": ev, "gesture": t.get("gesture"), "motion": t.get("motion"), "active": True,
            "overlap": round(events[ev] / len(seen), 3)}


def run(frames: Iterable[tuple[PointCloud, dict | None]], recogniser: Recogniser, sender=None, *,
        on_decision: Callable[[Decision], None] | None = None, heartbeat_s: float | None = 1.0,
        on_frame: Callable[[PointCloud, dict | None], None] | None = None) -> ServeResult:
    """Drive ``recogniser`` over (frame, truth) pairs; send each accepted gesture with ``sender``.
    ``on_frame(frame, truth)`` sees each frame before it is segmented (e.g. ``--ros2``, ``--record``)."""
    result = ServeResult()
    lock = threading.Lock()
    beat = Heartbeat(sender, heartbeat_s, lock=lock).start() if sender is not None and heartbeat_s else None
    truths: deque[tuple[float, dict | None]] = deque(maxlen=int(recogniser.segmenter.config.max_length_s
                                                                / recogniser.segmenter.frame_period_s) + 64)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    first_t = last_t = None

    def handle(decisions: list[Decision], t0: float, c0: float) -> None:
        for d in decisions:
            if d.sent and sender is not None:
                try:
                    with lock:
                        msg = sender.gesture(d.label, d.confidence, d.user)
                    d.seq = msg["seq"]
                except OSError as exc:  # no route to the robot: report it, keep recognising
                    d.sent, d.reason = False, f"send failed: {exc}"
            d.processing_s = time.perf_counter() - t0
            d.processing_cpu_s = time.thread_time() - c0
            if truths and any(tr is not None for _, tr in truths):
                d.truth = _segment_truth(d.segment, dict(truths))
            result.decisions.append(d)
            if on_decision is not None:
                on_decision(d)

    try:
        for frame, truth in frames:
            t0, c0 = time.perf_counter(), time.thread_time()
            result.frames += 1
            truths.append((frame.timestamp, truth))
            first_t = frame.timestamp if first_t is None else first_t
            last_t = frame.timestamp
            if on_frame is not None:
                on_frame(frame, truth)
            handle(recogniser.push(frame), t0, c0)
            if beat is not None:
                beat.progress()
        handle(recogniser.flush(), time.perf_counter(), time.thread_time())
    finally:
        if beat is not None:
            beat.stop()
            result.heartbeats = beat.sent
        result.wall_s = time.perf_counter() - wall0
        result.cpu_s = time.process_time() - cpu0
        result.stream_s = (last_t - first_t) if first_t is not None else 0.0
    return result


def drop_frames(frames: Iterable[tuple[PointCloud, Any]], fraction: float, seed: int = 0) -> Iterator[tuple[PointCloud, Any]]:
    """Lose ``fraction`` of the frames at random (robustness tests: a lossy radar link)."""
    if not 0.0 <= fraction < 1.0:  # checked on the call, not on the first frame
        raise ValueError(f"drop fraction: must be within [0, 1), got {fraction}")
    rng = random.Random(seed)
    return (item for item in frames if rng.random() >= fraction)


def print_decision(out: TextIO | None = None) -> Callable[[Decision], None]:
    """A callback writing each decision as one JSON line (stdout by default)."""
    def write(d: Decision) -> None:
        stream = out if out is not None else sys.stdout
        stream.write(json.dumps(d.to_dict(), ensure_ascii=False) + "\n")
        stream.flush()

    return write
