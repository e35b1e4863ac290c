"""Small stand-ins for the frame source and the pipeline, used where a test must not depend on the
simulator or a trained model (the dashboard's own behaviour is under test)."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from waveman.radar.pointcloud import PointCloud


class ScriptedSource:
    """A person at (distance_m, azimuth_deg) who moves a hand during ``events`` [(start_s, length_s)].

    Torso points are still (v = 0); hand points have |v| ~ 1 m/s while a gesture is on. Real time
    (``realtime=True``) paces frames at ``frame_period_s``; ``stop_after_s`` ends the stream.
    """

    def __init__(self, events=((1.0, 1.0),), distance_m=3.0, azimuth_deg=0.0, frame_period_s=0.05,
                 realtime=True, stop_after_s=None, points_per_frame=30, seed=0, t0=0.0):
        self.events = list(events)
        self.distance_m, self.azimuth_deg = distance_m, azimuth_deg
        self.frame_period_s = frame_period_s
        self.realtime = realtime
        self.stop_after_s = stop_after_s
        self.points_per_frame = points_per_frame
        self.rng = np.random.default_rng(seed)
        self.t0 = t0
        self._closed = threading.Event()
        self.yielded = 0

    def close(self):
        self._closed.set()

    def active(self, t):
        return any(a <= t < a + d for a, d in self.events)

    def frame(self, i):
        t = i * self.frame_period_s
        az = math.radians(self.azimuth_deg)
        cx, cy = self.distance_m * math.sin(az), self.distance_m * math.cos(az)
        n = self.points_per_frame
        x = cx + self.rng.normal(0, 0.12, n)
        y = cy + self.rng.normal(0, 0.08, n)
        z = self.rng.normal(0, 0.35, n)
        v = self.rng.normal(0, 0.02, n)
        if self.active(t):
            k = n // 3
            x[:k] = cx + 0.3 + 0.2 * math.sin(2 * math.pi * 2 * t) + self.rng.normal(0, 0.03, k)
            z[:k] = 0.3 + self.rng.normal(0, 0.03, k)
            v[:k] = 1.0 * math.cos(2 * math.pi * 2 * t) + np.sign(math.cos(2 * math.pi * 2 * t) + 1e-9) * 0.5
        return PointCloud.from_xyz(x, y, z, v, np.full(n, 1.0), snr=np.full(n, 15.0), frame_index=i,
                                   timestamp=self.t0 + t)

    def __iter__(self):
        start = time.monotonic()
        i = 0
        while not self._closed.is_set():
            t = i * self.frame_period_s
            if self.stop_after_s is not None and t >= self.stop_after_s:
                return
            if self.realtime:
                delay = start + t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            yield self.frame(i)
            self.yielded += 1
            i += 1


@dataclass
class Prediction:
    label: str
    confidence: float
    probabilities: dict = field(default_factory=dict)
    user: object = None
    usable: bool = True
    reason: str = ""


class FixedPipeline:
    """Answers ``label`` for any segment of >= 5 frames (and "none" otherwise)."""

    def __init__(self, label="wave", confidence=0.9, delay_s=0.0):
        self.label, self.confidence, self.delay_s = label, confidence, delay_s
        self.calls = 0

    def predict(self, frames):
        self.calls += 1
        if self.delay_s:
            time.sleep(self.delay_s)
        if len(frames) < 5:
            return Prediction("none", 0.0, {}, None, False, "too short")
        return Prediction(self.label, self.confidence, {self.label: self.confidence}, None, True, "")


class LinkedSource(ScriptedSource):
    """A stand-in that reports its own link, as the TI sources do (its fields are the test's to change)."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.link = SimpleNamespace(up=True, lost_frames=0, reconnects=0, error=None)


class RobotStatePoll:
    """A robot's state poll that answers an idle robot until ``ok`` is set False, then is refused."""

    def __init__(self):
        self.ok = True

    def __call__(self) -> dict:
        if not self.ok:
            raise OSError("connection refused")
        return {"event": "state", "x_m": 0.0, "y_m": 0.0, "heading_deg": 0.0, "action": "idle", "moving": False}
