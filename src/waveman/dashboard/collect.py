"""Guided recording of labelled gestures for one's own room (the Record panel and ``waveman collect``).

The person is prompted ("perform WAVE now: 3, 2, 1"); the gesture segmenter cuts the repetition
out of the live stream; it is shown for accept or redo; an accepted repetition is appended to the
HDF5 dataset at once with :func:`waveman.io.dataset.append_samples` (atomic rename), so a crash
loses at most the repetition in progress. The file has the simulator's metadata columns, with the
participant id, the position *name* and the *measured* user position (the alignment's estimate).

The session is a state machine driven by frame timestamps, so it behaves the same on a
real-time radar and on a replay run as fast as possible::

    countdown --(countdown_s)--> perform --segment--> review --accept--> countdown (next) ... done
                                    |                    `--redo--> countdown (same repetition)
                                    `--(timeout_s, no segment)--> countdown (same repetition)
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..features.align import align
from ..io.dataset import DatasetError, Sample, append_samples, open_dataset
from ..labels import GESTURES, NONE, REJECT_MOTIONS
from ..radar.pointcloud import PointCloud
from .live import centroid_user, segment_frames, user_to_dict

#: Metadata columns written for every recorded repetition (the simulator's standard columns).
META_COLUMNS = ("participant", "gesture", "label", "position", "distance_m", "azimuth_deg", "elevation_deg",
                "posture", "repetition", "seed", "fidelity", "kind")

#: ``fidelity`` value of recorded (not simulated) samples.
RECORDED = "recorded"


@dataclass(frozen=True)
class CollectionPlan:
    """What to record: each gesture ``repetitions`` times, by one participant at one named position."""

    out: Path
    gestures: tuple[str, ...] = ("wave",)
    repetitions: int = 20
    participant: str = "R001"
    position_name: str = "free"
    posture: str = "standing"
    countdown_s: float = 3.0
    timeout_s: float = 8.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))
        gestures = tuple(self.gestures)
        if not gestures:
            raise ValueError("gestures: give at least one gesture")
        known = (*GESTURES, *REJECT_MOTIONS)
        for g in gestures:
            if g not in known:
                raise ValueError(f"gestures: {g!r} is unknown; allowed: {', '.join(known)}")
        object.__setattr__(self, "gestures", gestures)
        if not isinstance(self.repetitions, int) or isinstance(self.repetitions, bool) or self.repetitions < 1:
            raise ValueError(f"repetitions: must be a positive integer, got {self.repetitions!r}")
        for name in ("participant", "position_name", "posture"):
            v = getattr(self, name)
            if not isinstance(v, str) or not v.strip():
                raise ValueError(f"{name}: must be a non-empty string, got {v!r}")
        if not self.countdown_s >= 0:
            raise ValueError(f"countdown_s: must be >= 0, got {self.countdown_s!r}")
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s: must be > 0, got {self.timeout_s!r}")
        if self.out.suffix not in (".h5", ".hdf5"):
            raise ValueError(f"out: {self.out} should be an .h5 file")

    @property
    def total(self) -> int:
        """Repetitions in the whole plan."""
        return len(self.gestures) * self.repetitions

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "CollectionPlan":
        """From the Record panel's JSON (gestures as a list or a comma-separated string)."""
        data = dict(data)
        unknown = set(data) - {f for f in cls.__dataclass_fields__}
        if unknown:
            raise ValueError(f"record: unknown field(s) {', '.join(sorted(unknown))}")
        if "out" not in data:
            raise ValueError("out: the dataset file to write is required")
        g = data.get("gestures", ("wave",))
        if isinstance(g, str):
            g = parse_gestures(g)
        data["gestures"] = tuple(g)
        for k in ("countdown_s", "timeout_s"):
            if k in data:
                data[k] = float(data[k])
        if "repetitions" in data and isinstance(data["repetitions"], str) and data["repetitions"].isdigit():
            data["repetitions"] = int(data["repetitions"])
        return cls(**data)


def parse_gestures(text: str) -> tuple[str, ...]:
    return tuple(g.strip() for g in text.split(",") if g.strip())


def measured_user(frames: Sequence[PointCloud]) -> dict | None:
    """The user position estimated from the repetition: the alignment's estimate (Section III-B),
    the points' centroid where the alignment found nobody."""
    try:
        aligned = align(list(frames))
    except ValueError:
        return centroid_user(frames)
    user = user_to_dict(getattr(aligned, "user", None))
    return user if (user and getattr(aligned, "usable", True)) else centroid_user(frames)


@dataclass
class Take:
    """A captured repetition waiting for accept or redo."""

    gesture: str
    repetition: int
    frames: list[PointCloud]
    user: dict | None

    def summary(self) -> dict:
        return {"gesture": self.gesture, "repetition": self.repetition, "frames": len(self.frames),
                "points": int(sum(len(f) for f in self.frames)),
                "duration_s": (self.frames[-1].timestamp - self.frames[0].timestamp) if self.frames else 0.0,
                "user": self.user}


class CollectionSession:
    """One guided recording; thread-safe (frames arrive on the source thread, clicks on another).

    ``segmenter`` is a fresh GestureSegmenter (``push(frame) -> list[Segment]``). ``on_change`` is
    called with :meth:`status` after every state change. ``auto_accept`` keeps every capture (for
    unattended runs). ``on_take(take, verdict)`` hears each repetition's fate: ``"captured"``,
    then ``"accepted"`` (saved) or ``"discarded"`` (redo, stop, a failed write), as
    ``collect --record`` labels the recorded frames with it.
    """

    def __init__(self, plan: CollectionPlan, segmenter: Any, radar_config: dict | None = None,
                 on_change: Callable[[dict], None] | None = None, auto_accept: bool = False,
                 user_estimator: Callable[[Sequence[PointCloud]], dict | None] = measured_user,
                 on_take: Callable[[Take, str], None] | None = None):
        self.plan = plan
        self.on_take = on_take
        #: values of the output file's extra meta columns in our rows (see check_output)
        self.fill = check_output(plan.out, radar_config)
        self.segmenter = segmenter
        self.radar_config = radar_config
        self.on_change = on_change
        self.auto_accept = auto_accept
        self.user_estimator = user_estimator
        self._lock = threading.RLock()
        self.state = "countdown"
        self.gesture_index = 0
        self.repetition = 0
        self.saved = 0
        self.missed = 0
        self.take: Take | None = None
        self.message = ""
        self.error: str | None = None
        self._phase_start: float | None = None  # frame time the current countdown/perform began
        self._now: float | None = None
        self._last_count: int | None = None

    # -- queries -------------------------------------------------------------------
    @property
    def gesture(self) -> str:
        return self.plan.gestures[min(self.gesture_index, len(self.plan.gestures) - 1)]

    @property
    def total(self) -> int:
        return self.plan.total

    @property
    def done(self) -> bool:
        return self.state in ("done", "stopped", "error")

    def prompt(self) -> str:
        if self.state == "countdown":
            left = self._count_left()
            return f"perform {self.gesture.upper()} now: {left}" if left else f"perform {self.gesture.upper()} now"
        if self.state == "perform":
            return f"perform {self.gesture.upper()} now"
        if self.state == "review":
            return f"{self.gesture.upper()} {self.repetition + 1}/{self.plan.repetitions} captured: accept or redo?"
        if self.state == "done":
            return f"done: {self.saved} repetitions saved to {self.plan.out}"
        if self.state == "error":
            return f"error: {self.error}"
        return f"stopped: {self.saved} repetitions saved to {self.plan.out}"

    def _count_left(self) -> int:
        if self._phase_start is None or self._now is None:
            return int(round(self.plan.countdown_s))
        remaining = self.plan.countdown_s - (self._now - self._phase_start)
        return max(0, int(-(-remaining // 1)))  # ceil: 3, 2, 1

    def status(self) -> dict:
        with self._lock:
            return {"type": "record", "state": self.state, "prompt": self.prompt(), "message": self.message,
                    "gesture": self.gesture, "gesture_index": self.gesture_index,
                    "repetition": self.repetition, "repetitions": self.plan.repetitions,
                    "gestures": list(self.plan.gestures), "saved": self.saved, "total": self.total,
                    "missed": self.missed, "out": str(self.plan.out), "participant": self.plan.participant,
                    "position_name": self.plan.position_name,
                    "take": self.take.summary() if self.take else None, "error": self.error}

    def _changed(self) -> None:
        if self.on_change is not None:
            self.on_change(self.status())

    def _verdict(self, take: Take, verdict: str) -> None:
        if self.on_take is not None:
            self.on_take(take, verdict)

    # -- the stream ------------------------------------------------------------------
    def push(self, frame: PointCloud) -> None:
        """Feed one live frame (the segmenter sees every frame so its background estimate stays warm)."""
        with self._lock:
            if self.done:
                return
            segments = self.segmenter.push(frame)
            self._now = float(frame.timestamp)
            if self._phase_start is None:
                self._phase_start = self._now
            changed = False
            if self.state == "countdown":
                count = self._count_left()
                if count != self._last_count:
                    self._last_count, changed = count, True
                if self._now - self._phase_start >= self.plan.countdown_s:
                    self._enter("perform", "")
                    changed = False
            elif self.state == "perform":
                for seg in segments:
                    frames = segment_frames(seg)
                    # only a gesture that ends after the prompt said "now" counts
                    if frames and frames[-1].timestamp >= self._phase_start:
                        self._capture(frames)
                        return
                if self._now - self._phase_start >= self.plan.timeout_s:
                    self.missed += 1
                    self._enter("countdown", f"no {self.gesture} detected in {self.plan.timeout_s:g} s: again")
                    return
            if changed:
                self._changed()

    def _enter(self, state: str, message: str) -> None:
        self.state = state
        self.message = message
        self._phase_start = self._now
        self._last_count = self._count_left() if state == "countdown" else None
        self._changed()

    def _capture(self, frames: list[PointCloud]) -> None:
        self.take = Take(self.gesture, self.repetition, frames, self.user_estimator(frames))
        self._verdict(self.take, "captured")
        if self.auto_accept:
            self.accept()
        else:
            self._enter("review", "")

    # -- the person's answers -----------------------------------------------------------
    def sample(self, take: Take) -> Sample:
        """The dataset row of an accepted take, with the simulator's metadata columns."""
        user = take.user or {}
        label = take.gesture if take.gesture in GESTURES else NONE
        meta = {
            "participant": self.plan.participant, "gesture": take.gesture, "label": label,
            "position": self.plan.position_name,
            "distance_m": float(user.get("range_m", float("nan"))),
            "azimuth_deg": float(user.get("azimuth_deg", float("nan"))),
            "elevation_deg": float(user.get("elevation_deg", float("nan"))),
            "posture": self.plan.posture, "repetition": int(take.repetition), "seed": -1,
            "fidelity": RECORDED, "kind": "gesture" if take.gesture in GESTURES else "reject",
        }
        meta.update(self.fill)
        return Sample(frames=list(take.frames), meta=meta)

    def accept(self) -> None:
        with self._lock:
            if self.take is None:
                raise RuntimeError(f"accept: nothing captured (state {self.state})")
            take, self.take = self.take, None
            try:
                append_samples(self.plan.out, [self.sample(take)], radar_config=self.radar_config,
                               attrs={"source": "waveman collect"})
            except Exception as exc:
                self.error = f"writing {self.plan.out}: {exc}"
                self._verdict(take, "discarded")
                self._enter("error", self.error)
                raise
            self._verdict(take, "accepted")
            self.saved += 1
            self.repetition += 1
            if self.repetition >= self.plan.repetitions:
                self.repetition = 0
                self.gesture_index += 1
            if self.gesture_index >= len(self.plan.gestures):
                self.gesture_index = len(self.plan.gestures) - 1
                self._enter("done", f"saved {self.saved}")
            else:
                self._enter("countdown", f"saved {take.gesture} {take.repetition + 1}")

    def redo(self) -> None:
        with self._lock:
            if self.state != "review":
                raise RuntimeError(f"redo: nothing to redo (state {self.state})")
            take, self.take = self.take, None
            self._verdict(take, "discarded")
            self._enter("countdown", "redo")

    def stop(self) -> None:
        with self._lock:
            if not self.done:
                take, self.take = self.take, None
                if take is not None:
                    self._verdict(take, "discarded")
                self._enter("stopped", "stopped")


def check_output(path: Path, radar_config: dict | None = None) -> dict[str, Any]:
    """Check the file we will append to; return the values its extra meta columns get in our rows.

    An existing file must be a readable WaveMan dataset holding every column we write. Columns
    it has beyond ours (a simulated dataset's ``onset_frame``, ``facing_deg``...) are filled
    with "unknown" values (NaN, -1, False, ""), so recordings can be appended to a copy of a
    simulated dataset and trained on together.
    """
    if not path.exists():
        return {}
    ds = open_dataset(path)
    ours, theirs = (radar_config or {}).get("name"), ds.radar_config.get("name")
    if ours and theirs and ours != theirs:
        raise DatasetError(f"{path}: holds {theirs} radar data; this source is a {ours} radar")
    missing = [c for c in META_COLUMNS if c not in ds.meta]
    if missing and len(ds):
        raise DatasetError(f"{path}: cannot append recordings, the file has no meta column(s) "
                           f"{', '.join(missing)}")
    fill: dict[str, Any] = {}
    for name, col in ds.meta.items():
        if name in META_COLUMNS:
            continue
        kind = np.asarray(col).dtype.kind
        fill[name] = {"f": float("nan"), "i": -1, "u": 0, "b": False}.get(kind, "")
    return fill
