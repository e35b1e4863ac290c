"""Motion-energy gesture segmentation of a frame stream, with hysteresis (online, causal).

The motion energy of a frame is the number of its points that move (``|v| >= min_speed_mps``)
inside the range gate; a short moving average smooths it. A segment starts when the smoothed
energy reaches ``start_energy`` and ends once the raw energy has stayed below ``end_energy``
(< start: the hysteresis) for ``end_hold_s``, or for ``pause_hold_s`` while the segment is
shorter than ``complete_length_s``: gestures hold still at their turning points (the pushed
hand before it returns), and a short hold there would cut the gesture in two. The frames of a segment run from ``pre_roll_s`` before the
start to the last frame above ``end_energy`` (the quiet tail is cut, as in a training sample).
Segments shorter than ``min_length_s`` are dropped; one that reaches ``max_length_s`` (walking,
continuous motion) is emitted once with ``reason = "too_long"`` and the segmenter then waits for
quiet. After a segment a ``cooldown_s`` passes before the next can start; motion that began
within the cooldown has to stop first (the segmenter never starts in the middle of a motion).

All times are in seconds and read from the frame timestamps, so the same configuration works
at 20 frames/s (the paper's radar) and 10 frames/s (mHomeGes), and with dropped frames.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..configio import ConfigError, from_dict, read_toml
from ..radar.pointcloud import PointCloud


@dataclass(frozen=True)
class SegmentConfig:
    min_speed_mps: float = 0.1
    min_range_m: float = 0.3
    max_range_m: float = 8.0
    smooth_s: float = 0.1
    start_energy: float = 2.0
    end_energy: float = 1.0
    end_hold_s: float = 0.25
    #: a segment shorter than ``complete_length_s`` is probably a gesture's first stroke (the hand
    #: holds still at its turning point): it waits ``pause_hold_s`` of quiet before it ends
    pause_hold_s: float = 0.5
    complete_length_s: float = 1.2
    pre_roll_s: float = 0.15
    min_length_s: float = 0.4
    max_length_s: float = 4.0
    cooldown_s: float = 0.3

    def __post_init__(self) -> None:
        for name in ("min_speed_mps", "min_range_m", "smooth_s", "end_hold_s", "pre_roll_s", "cooldown_s",
                     "end_energy", "complete_length_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name}: must be >= 0, got {v}")
        if not self.max_range_m > self.min_range_m:
            raise ConfigError(f"max_range_m: must exceed min_range_m ({self.min_range_m}), got {self.max_range_m}")
        if not self.start_energy > self.end_energy:
            raise ConfigError(f"start_energy: must exceed end_energy ({self.end_energy}) for hysteresis, "
                              f"got {self.start_energy}")
        if not self.pause_hold_s >= self.end_hold_s:
            raise ConfigError(f"pause_hold_s: must be >= end_hold_s ({self.end_hold_s}), got {self.pause_hold_s}")
        if not 0 < self.min_length_s < self.max_length_s:
            raise ConfigError(f"min_length_s/max_length_s: need 0 < {self.min_length_s} < {self.max_length_s}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SegmentConfig":
        return from_dict(cls, data, "segment")

    @classmethod
    def preset(cls, name: str) -> "SegmentConfig":
        """``default`` (the paper's 20 frames/s radar: a short hold keeps the response quick) or
        ``mhomeges`` (real IWR1443 recordings, whose repetitions hold runs of up to ~4 empty
        frames at 10 frames/s, so the hold must bridge them)."""
        if name not in SEGMENT_PRESETS:
            raise ConfigError(f"segment preset {name!r}: expected one of {', '.join(SEGMENT_PRESETS)}")
        return SEGMENT_PRESETS[name]


SEGMENT_PRESETS: dict[str, SegmentConfig] = {
    "default": SegmentConfig(),
    "mhomeges": SegmentConfig(end_hold_s=0.45),
}


def motion_energy(frame: PointCloud, config: SegmentConfig) -> float:
    """Number of moving points inside the range gate (static clutter and far returns excluded)."""
    if len(frame) == 0:
        return 0.0
    m = (np.abs(frame.velocity) >= config.min_speed_mps) & (frame.range >= config.min_range_m) \
        & (frame.range <= config.max_range_m)
    return float(np.count_nonzero(m))


@dataclass
class Segment:
    """One candidate gesture: its frames and when it was found."""

    frames: list[PointCloud]
    start_s: float           # timestamp of the first frame
    end_s: float             # timestamp of the last frame
    detected_s: float        # timestamp of the frame that closed the segment
    reason: str              # "complete", "too_long" or "end_of_stream"
    peak_energy: float

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    def summary(self) -> dict[str, Any]:
        return {"start_s": round(self.start_s, 3), "end_s": round(self.end_s, 3),
                "detected_s": round(self.detected_s, 3), "frames": len(self.frames), "reason": self.reason,
                "peak_energy": round(self.peak_energy, 2)}


@dataclass
class SegmentStats:
    segments: int = 0
    too_short: int = 0
    too_long: int = 0
    frames: int = 0


class GestureSegmenter:
    """``push(frame) -> list[Segment]`` (zero or one), ``flush()`` at the end of a stream."""

    def __init__(self, config: SegmentConfig | None = None, frame_period_s: float = 0.05):
        if not frame_period_s > 0:
            raise ValueError(f"frame_period_s: must be positive, got {frame_period_s}")
        self.config = config or SegmentConfig()
        self.frame_period_s = float(frame_period_s)
        self.stats = SegmentStats()
        n_smooth = max(1, int(round(self.config.smooth_s / frame_period_s)))
        self._recent: deque[tuple[float, float]] = deque(maxlen=n_smooth)   # (t, energy)
        n_pre = max(0, int(round(self.config.pre_roll_s / frame_period_s)))
        self._pre: deque[PointCloud] = deque(maxlen=n_pre)
        self._state = "idle"          # idle | active | overlong
        self._frames: list[PointCloud] = []
        self._last_active_s = -math.inf
        self._last_active_n = 0       # frames of the segment up to the last active one
        self._peak = 0.0
        self._cooldown_until = -math.inf
        self.energy = 0.0

    @property
    def active(self) -> bool:
        """True while a candidate gesture is being collected (from its start until it closes).

        False while idle, in the cooldown, and after an over-long motion was emitted as
        ``too_long`` while the segmenter waits for quiet: no segment is in progress then.
        """
        return self._state == "active"

    def smoothed_energy(self, frame: PointCloud, energy: float) -> float:
        t = frame.timestamp
        self._recent.append((t, energy))
        # frames lost from the stream still count as time: average over the window's span
        span = max(self.config.smooth_s, self.frame_period_s)
        vals = [e for (ti, e) in self._recent if t - ti < span - 1e-9]
        return sum(vals) / max(len(vals), 1)

    def push(self, frame: PointCloud) -> list[Segment]:
        cfg = self.config
        self.stats.frames += 1
        t = frame.timestamp
        raw = motion_energy(frame, cfg)
        e = self.energy = self.smoothed_energy(frame, raw)
        out: list[Segment] = []
        if self._state == "idle":
            if t < self._cooldown_until and raw >= cfg.end_energy:
                # motion that began during the cooldown must end first: it is the tail of the
                # last gesture or the start of one we would only see part of
                self._cooldown_until = max(self._cooldown_until, t + 1.5 * self.frame_period_s)
            if e >= cfg.start_energy and t >= self._cooldown_until:
                self._state = "active"
                self._frames = [*self._pre, frame]
                self._last_active_s, self._last_active_n, self._peak = t, len(self._frames), e
            else:
                self._pre.append(frame)
            return out
        if self._state == "active":
            self._frames.append(frame)
            self._peak = max(self._peak, e)
            # the end is judged on the raw energy: smoothing would only delay the response
            if raw >= cfg.end_energy:
                self._last_active_s, self._last_active_n = t, len(self._frames)
            if self._frames[-1].timestamp - self._frames[0].timestamp >= cfg.max_length_s:
                self.stats.too_long += 1
                self.stats.segments += 1
                out.append(self._make(t, "too_long", len(self._frames)))
                self._state = "overlong"
            elif t - self._last_active_s >= self._hold():
                seg = self._make(t, "complete", self._last_active_n)
                self._keep(seg, out)
                self._to_idle(t)
            return out
        # overlong: wait for quiet before looking for the next start
        if raw >= cfg.end_energy:
            self._last_active_s = t
        elif t - self._last_active_s >= cfg.end_hold_s:
            self._to_idle(t)
        return out

    def _make(self, t: float, reason: str, n: int) -> Segment:
        frames = self._frames[:n]
        return Segment(frames=frames, start_s=frames[0].timestamp, end_s=frames[-1].timestamp,
                       detected_s=t, reason=reason, peak_energy=self._peak)

    def _hold(self) -> float:
        """Quiet needed to close the open segment: longer while it is too short to be a whole gesture."""
        span = self._frames[self._last_active_n - 1].timestamp - self._frames[0].timestamp
        return self.config.end_hold_s if span >= self.config.complete_length_s else self.config.pause_hold_s

    def _keep(self, seg: Segment, out: list[Segment]) -> None:
        # a segment spans (frames - 1) periods; count its last frame's period too
        if seg.duration_s + self.frame_period_s >= self.config.min_length_s - 1e-9:
            self.stats.segments += 1
            out.append(seg)
        else:
            self.stats.too_short += 1

    def _to_idle(self, t: float) -> None:
        self._state = "idle"
        self._frames = []
        self._pre.clear()
        self._cooldown_until = t + self.config.cooldown_s

    def flush(self) -> list[Segment]:
        """The open segment at the end of a stream, if long enough."""
        out: list[Segment] = []
        if self._state == "active" and self._frames:
            self._keep(self._make(self._frames[-1].timestamp, "end_of_stream", self._last_active_n), out)
        last_t = self._frames[-1].timestamp if self._frames else -math.inf
        self._to_idle(last_t)
        return out


def segment_with_truth(frames_with_truth, segmenter: GestureSegmenter) -> tuple[list[tuple[float, float]], list[Segment]]:
    """Segment a stream of ``(frame, truth)``; returns the truth events' (start, end) times and the segments.

    ``truth["active"]`` marks the frames of event ``truth["event"]`` (sources' ``frames_with_truth``).
    """
    events: dict[Any, list[float]] = {}
    segments: list[Segment] = []
    for frame, truth in frames_with_truth:
        if truth and truth.get("active"):
            events.setdefault(truth["event"], []).append(frame.timestamp)
        segments += segmenter.push(frame)
    segments += segmenter.flush()
    return [(min(t), max(t)) for t in events.values()], segments


def served_segments(frames, segmenter: GestureSegmenter) -> list[list[PointCloud]]:
    """The frames of every segment ``segmenter`` gives the model over the stream ``frames`` (PointCloud
    or (PointCloud, truth) items): what the runtime classifies, over-long segments left out as the
    recogniser leaves them out."""
    out: list[list[PointCloud]] = []
    for item in frames:
        frame = item[0] if isinstance(item, tuple) else item
        out.extend(list(s.frames) for s in segmenter.push(frame) if s.reason != "too_long")
    out.extend(list(s.frames) for s in segmenter.flush() if s.reason != "too_long")
    return out


def covering(segments: list[Segment], start_s: float, end_s: float) -> list[Segment]:
    """The segments that overlap more than half of the event ``[start_s, end_s]``."""
    need = 0.5 * max(end_s - start_s, 1e-9)
    return [s for s in segments if min(s.end_s, end_s) - max(s.start_s, start_s) > need]


def load_segment_config(text: str) -> SegmentConfig:
    """``--segment``: a preset name (:data:`SEGMENT_PRESETS`) or a TOML file of SegmentConfig fields."""
    if text in SEGMENT_PRESETS:
        return SegmentConfig.preset(text)
    if not Path(text).is_file():
        raise ValueError(f"--segment {text!r}: neither a preset ({', '.join(SEGMENT_PRESETS)}) nor a TOML file")
    return SegmentConfig.from_dict(read_toml(text))
