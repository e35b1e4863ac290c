"""The dashboard's view of a live frame stream: points, segments, decisions and spectrograms.

:class:`SourceRunner` reads a frame source in its own thread (sources block for real time);
:class:`LiveProcessor` turns each frame into JSON messages for the page: the point cloud of the
frame, and, when the gesture segmenter closes a segment, the recogniser's decision with the raw
and aligned time-spectrograms of that segment (the network's input channels).
"""

from __future__ import annotations

import collections
import dataclasses
import json
import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from ..features.align import AlignConfig, align
from ..features.spectrogram import FeatureConfig, spectrograms
from ..radar.pointcloud import PointCloud
from ..runtime.serve import Decision

log = logging.getLogger("waveman.dashboard")

#: Decisions kept for the page's history list.
HISTORY_LENGTH = 10

#: Spectrogram channel -> (the quantity on its bin axis, its unit), for the page's axes.
CHANNEL_AXES = {"RT": ("range", "m"), "DT": ("Doppler", "m/s"), "HT": ("azimuth", "deg"),
                "ET": ("elevation", "deg"), "XT": ("x", "m"), "YT": ("y", "m"), "ZT": ("z", "m"),
                "ST": ("SNR", "dB")}


def dumps(message: dict) -> str:
    """Compact JSON; NaN/inf become null so the browser's JSON.parse never fails."""
    return json.dumps(_finite(message), separators=(",", ":"), allow_nan=False)


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.generic):
        return _finite(obj.item())
    return obj


def _rounded(a: np.ndarray, decimals: int = 3) -> list[float]:
    a = np.asarray(a, dtype=np.float64)
    return np.round(np.where(np.isfinite(a), a, 0.0), decimals).tolist()


def segment_frames(segment: Any) -> list[PointCloud]:
    """The frames of a segmenter's segment (an object with ``.frames``, or a plain list)."""
    frames = getattr(segment, "frames", segment)
    return list(frames)


def user_to_dict(user: Any) -> dict | None:
    """A UserPosition (or dict) as JSON: range_m, azimuth_deg, elevation_deg, x, y, z."""
    if user is None:
        return None
    if isinstance(user, dict):
        return dict(user)
    if hasattr(user, "to_dict"):
        return dict(user.to_dict())
    return {k: float(getattr(user, k)) for k in ("range_m", "azimuth_deg", "elevation_deg", "x", "y", "z")
            if hasattr(user, k)}


def centroid_user(frames: Sequence[PointCloud]) -> dict | None:
    """Amplitude-weighted centroid of all points, as a user position (fallback when alignment is absent)."""
    pts = [f.to_array() for f in frames if len(f)]
    if not pts:
        return None
    a = np.concatenate(pts)
    w = np.maximum(a[:, 4].astype(np.float64), 1e-12)
    x, y, z = (np.sum(a[:, i] * w) / np.sum(w) for i in range(3))
    r = math.sqrt(x * x + y * y + z * z)
    return {"range_m": r, "azimuth_deg": math.degrees(math.atan2(x, y)),
            "elevation_deg": math.degrees(math.asin(z / r)) if r > 0 else 0.0, "x": x, "y": y, "z": z}


def duration_s(frames: Sequence[PointCloud]) -> float:
    """Time the frames cover: n frames of the mean spacing of their timestamps (0 for one frame)."""
    if len(frames) < 2:
        return 0.0
    span = float(frames[-1].timestamp) - float(frames[0].timestamp)
    return max(span, 0.0) * len(frames) / (len(frames) - 1)


def frame_message(frame: PointCloud, fps: float | None, active: bool) -> dict:
    return {
        "type": "frame", "i": int(frame.frame_index), "t": float(frame.timestamp), "n": len(frame),
        "x": _rounded(frame.x), "y": _rounded(frame.y), "z": _rounded(frame.z),
        "v": _rounded(frame.velocity), "snr": _rounded(frame.snr, 1),
        "fps": fps, "active": bool(active),
    }


def heatmap(spec: np.ndarray) -> dict:
    """(C, H, T) float -> per-channel 0..255 integers (the page colours them), with each channel's range."""
    spec = np.nan_to_num(np.asarray(spec, dtype=np.float64))
    if spec.ndim != 3:
        raise ValueError(f"spectrogram: expected (C, H, T), got shape {spec.shape}")
    chans, lo_hi = [], []
    for c in spec:
        lo, hi = float(c.min()), float(c.max())
        q = np.zeros_like(c) if hi <= lo else (c - lo) / (hi - lo)
        chans.append(np.round(q * 255).astype(int).tolist())
        lo_hi.append([lo, hi])
    return {"shape": list(spec.shape), "data": chans, "range": lo_hi}


@dataclass
class FeatureView:
    """Raw and aligned spectrograms of a segment, the way the pipeline computes them.

    ``config`` (the FeatureConfig) gives the bin axes: each channel's quantity, unit and range.
    """

    spectrogram_fn: Callable[[list[PointCloud]], np.ndarray]
    align_fn: Callable[[list[PointCloud]], Any] | None
    channels: tuple[str, ...]
    config: Any = None

    @classmethod
    def for_pipeline(cls, pipeline: Any = None) -> "FeatureView":
        """The pipeline's own feature and alignment settings (``pipeline.spec``), else the defaults."""
        spec = getattr(pipeline, "spec", None)
        fc = getattr(spec, "features", None)
        ac = getattr(spec, "align", None)
        fc = fc if isinstance(fc, FeatureConfig) else FeatureConfig()
        ac = ac if isinstance(ac, AlignConfig) else AlignConfig()
        method = getattr(spec, "align_method", "paper")
        return cls(lambda fr: spectrograms(fr, fc), lambda fr: align(fr, config=ac, method=method),
                   tuple(fc.channels), fc)

    def axes(self) -> list[dict] | None:
        """Per channel: ``quantity``, ``unit``, ``lo``, ``hi`` of its bin axis (None without a config)."""
        if self.config is None:
            return None
        out = []
        for c in self.channels:
            edges = self.config.edges(c)
            quantity, unit = CHANNEL_AXES.get(c, (c, ""))
            out.append({"channel": c, "quantity": quantity, "unit": unit, "lo": float(edges[0]),
                        "hi": float(edges[-1])})
        return out

    def compute(self, frames: list[PointCloud]) -> dict:
        raw = self.spectrogram_fn(frames)
        out: dict[str, Any] = {"channels": list(self.channels) or [f"ch{i}" for i in range(len(raw))],
                               "axes": self.axes(), "raw": {**heatmap(raw), "duration_s": duration_s(frames)},
                               "aligned": None}
        if self.align_fn is not None:
            aligned = self.align_fn(frames)
            if getattr(aligned, "usable", True) and getattr(aligned, "frames", None):
                out["aligned"] = {**heatmap(self.spectrogram_fn(list(aligned.frames))),
                                  "duration_s": duration_s(list(aligned.frames))}
            out["user"] = user_to_dict(getattr(aligned, "user", None))
        return out


def segmenter_active(segmenter: Any) -> bool:
    """Whether the segmenter is inside a candidate gesture right now (its public ``active``)."""
    return segmenter is not None and bool(segmenter.active)


@dataclass
class _Unclassified:
    """What the page shows for a segment when no model is loaded."""

    segment: Any
    label: str = "none"
    predicted: str = "none"
    confidence: float = 0.0
    sent: bool = False
    reason: str = "no model loaded"
    user: dict | None = None


class LiveProcessor:
    """Frame -> page messages; completed segment -> decision message. Runs in the source thread.

    ``recogniser`` is the runtime's :class:`~waveman.runtime.serve.Recogniser` (segmenter +
    pipeline + rejection + cooldown: the decisions ``waveman serve`` makes); without one, a bare
    ``segmenter`` still shows the segments and their spectrograms. ``sender`` (a
    :class:`~waveman.robot.protocol.Sender`) sends accepted gestures to a robot bridge.
    ``range_doppler`` (a :class:`~waveman.dashboard.rangedoppler.RangeDopplerMap`) adds the
    decaying range-Doppler map to every frame message (``rd``). ``outputs`` (a
    :class:`waveman.ros2.outputs.Outputs`: ``--ros2``, ``--record``) gets each decision as
    ``waveman serve`` gives it (:func:`serve_decision`); the frames reach it from the source thread.
    ``emit(channel, message_dict)`` receives every message.
    """

    def __init__(self, emit: Callable[[str, dict], None], recogniser: Any = None, segmenter: Any = None,
                 features: FeatureView | None = None, sender: Any = None, sender_lock: threading.Lock | None = None,
                 hold_commands: Callable[[], str | None] | None = None, history: int = HISTORY_LENGTH,
                 range_doppler: Any = None, outputs: Any = None):
        self.emit = emit
        self.outputs = outputs
        self.range_doppler = range_doppler
        self.recogniser = recogniser
        self.segmenter = recogniser.segmenter if recogniser is not None else segmenter
        self.features = features
        self.sender = sender
        self.sender_lock = sender_lock or threading.Lock()
        #: returns why accepted gestures must not go to the robot now (e.g. a recording runs), or None
        self.hold_commands = hold_commands or (lambda: None)
        self.history: collections.deque = collections.deque(maxlen=history)
        self._arrivals: collections.deque = collections.deque(maxlen=21)
        self.frames_seen = 0
        self.decisions = 0

    def _fps(self) -> float | None:
        if len(self._arrivals) < 2:
            return None
        span = self._arrivals[-1] - self._arrivals[0]
        return (len(self._arrivals) - 1) / span if span > 0 else None

    def push(self, frame: PointCloud) -> None:
        t0 = time.perf_counter()
        self._arrivals.append(time.monotonic())
        self.frames_seen += 1
        if self.recogniser is not None:
            decisions = self.recogniser.push(frame)
        elif self.segmenter is not None:
            decisions = [_Unclassified(seg) for seg in self.segmenter.push(frame)]
        else:
            decisions = []
        for d in decisions:
            self.publish_decision(d, t0)
        msg = frame_message(frame, self._fps(), segmenter_active(self.segmenter))
        if self.range_doppler is not None:
            self.range_doppler.push(frame)
            msg["rd"] = self.range_doppler.message()
        self.emit("frame", msg)

    def publish_decision(self, d: Any, t0: float) -> dict:
        """Send an accepted gesture on, then publish the decision with its latency and spectrograms.

        ``latency_ms``: the closing frame's arrival -> decision made (and datagram sent), the
        runtime's processing latency.
        """
        seq, sent = None, False
        accepted, reason = bool(d.sent), str(d.reason)  # the runtime's "sent" = accepted as a command
        held = self.hold_commands() if accepted else None
        if held:
            accepted, reason = False, f"not sent: {held}"
        elif accepted and self.sender is not None:
            try:
                with self.sender_lock:
                    seq = self.sender.gesture(d.label, d.confidence, d.user)["seq"]
                sent = True
            except OSError as exc:  # robot bridge not reachable: show it, keep running
                reason = f"not sent: {exc}"
                log.warning("sending %s: %s", d.label, exc)
        elif accepted:
            reason = "accepted (no robot link)"
        latency_ms = (time.perf_counter() - t0) * 1e3
        if self.outputs is not None:  # as serve: a gesture the robot link failed to take is not "sent"
            self.outputs.decision(serve_decision(d, accepted and (sent or self.sender is None), reason, seq,
                                                 latency_ms / 1e3))
        frames = segment_frames(d.segment)
        summary = d.segment.summary() if hasattr(d.segment, "summary") else {}
        msg: dict[str, Any] = {
            "type": "decision", "label": str(d.label), "predicted": str(d.predicted),
            "confidence": float(d.confidence), "accepted": accepted, "sent": sent, "seq": seq, "reason": reason,
            "user": user_to_dict(d.user), "latency_ms": latency_ms, "frames": len(frames),
            "t": float(frames[-1].timestamp) if frames else None, "segment": summary,
        }
        if self.features is not None and frames:
            try:
                spec = self.features.compute(frames)
                user = spec.pop("user", None)
                msg["user"] = msg["user"] or user
                msg["spec"] = spec
            except Exception as exc:  # a display aid must not stop the live view
                log.warning("spectrogram of segment failed: %s", exc)
                msg["spec"] = None
        if msg["user"] is None and frames:
            msg["user"] = centroid_user(frames)
        self.decisions += 1
        self.history.appendleft({"label": msg["label"], "predicted": msg["predicted"], "confidence": msg["confidence"],
                                 "reason": msg["reason"], "t": msg["t"], "latency_ms": latency_ms})
        msg["history"] = list(self.history)
        self.emit("decision", msg)
        return msg


def serve_decision(d: Any, sent: bool, reason: str, seq: int | None, processing_s: float) -> Decision:
    """The dashboard's decision as the runtime's :class:`~waveman.runtime.serve.Decision`, what the
    ROS 2 outputs publish (without a model: label ``none``, the segment and its reason)."""
    if isinstance(d, Decision):
        return dataclasses.replace(d, sent=sent, reason=reason, seq=seq, processing_s=processing_s)
    return Decision(str(d.label), float(d.confidence), sent, reason, d.segment, predicted=str(d.predicted),
                    user=user_to_dict(d.user), seq=seq, processing_s=processing_s)


class SourceRunner:
    """Iterate a frame source in a daemon thread and hand each frame to the listeners.

    ``truth_listeners`` get ``(frame, ground truth or None)`` first (the source's
    ``frames_with_truth()`` where it has one). ``stop()`` asks the loop to end after the current
    frame and closes the source.
    """

    def __init__(self, source: Any, listeners: Sequence[Callable[[PointCloud], None]],
                 on_end: Callable[[BaseException | None], None] | None = None, name: str = "waveman-source",
                 truth_listeners: Sequence[Callable[[PointCloud, dict | None], None]] = ()):
        self.source = source
        self.listeners = list(listeners)
        self.truth_listeners = list(truth_listeners)
        self.on_end = on_end
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.error: BaseException | None = None
        self.frames = 0
        #: time.monotonic() of the last frame (None before the first)
        self.last_frame_at: float | None = None

    def start(self) -> "SourceRunner":
        self._thread.start()
        return self

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        with_truth = getattr(self.source, "frames_with_truth", None)
        try:
            items = with_truth() if self.truth_listeners and with_truth else ((f, None) for f in self.source)
            for frame, truth in items:
                if self._stop.is_set():
                    break
                self.frames += 1
                self.last_frame_at = time.monotonic()
                for fn in self.truth_listeners:
                    fn(frame, truth)
                for fn in self.listeners:
                    fn(frame)
        except BaseException as exc:  # reported to on_end, the thread must not die silently
            if not self._stop.is_set():
                self.error = exc
                log.exception("frame source failed")
        finally:
            if self.on_end is not None:
                self.on_end(self.error)

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        close = getattr(self.source, "close", None)
        if close is not None:
            try:
                close()
            except Exception as exc:
                log.warning("closing the source: %s", exc)
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)
