"""Score a model bundle on real recordings as the robot sees them: each file streamed through serve's loop.

Every selected recording file is opened as ``waveman serve --source mhomeges:FILE`` opens it
(:func:`waveman.io.sources.open_source`: missing frame numbers are empty frames) and run, unpaced,
through a fresh :class:`~waveman.runtime.serve.Recogniser` per file with the segmentation serve
uses for these recordings (``--segment mhomeges``, :data:`SEGMENT_PRESET`) and serve's default
rejection (:class:`~waveman.runtime.serve.DecisionConfig`), by :func:`waveman.runtime.serve.run`.

Ground truth is the file's repetitions as its frame gaps mark them
(:func:`waveman.io.mhomeges.split_repetitions`, the rule of ``--mode instances``), in frame
numbers. The file's last segment (the volunteer walking up to stop the recording) is not scored.
Scoring (:func:`score_file`): a repetition is *correct* when exactly one sent decision overlaps it
in frame time and names its gesture, *missed* with none, *wrong* with one naming another, and
*multiple* with two or more. A sent decision that overlaps no repetition is a *false command*,
unless it overlaps the last segment (then it is ignored). Repetitions of a gesture the bundle
does not know are not scored; sent decisions on them are counted apart. In the daily-motion
files (``dailyRandom/``) every sent decision is a false command.

Per participant (``adapt`` / ``enroll``): with ``adapt="online"`` one
:class:`~waveman.runtime.adapt.OnlineAdapter` serves all of a participant's files, streamed in
order (distance, then gesture), as ``waveman serve --adapt online`` would serve that person
recording them one after another; its AdaBN updates run right after each decision
(``synchronous``), so the figures do not depend on thread timing. With ``enroll=K`` each
participant is first enrolled (:func:`waveman.train.enroll.enroll`) with their first K
repetitions of every gesture, taken from their files in the same order; those repetitions are then
not scored, and decisions on them count neither as answers nor as false commands.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

import numpy as np

from ..io import mhomeges
from ..io.import_cli import ServedCut
from ..io.sources import open_source
from ..pipeline import load_pipeline
from ..progress import bar
from ..radar.pointcloud import PointCloud
from ..runtime.adapt import AdaptConfig, OnlineAdapter
from ..runtime.segment import SegmentConfig
from ..runtime.serve import Decision, DecisionConfig, Recogniser, run
from ..train.enroll import EnrolmentError, enroll as enroll_person
from .crossdistance.data import key
from .recordings import _block, _sha256, _unmatched, _write_atomic, check_frame_period

#: The segmentation ``waveman serve --segment mhomeges`` uses for these recordings.
SEGMENT_PRESET = "mhomeges"
#: Outcomes of a scored repetition; all but ``correct`` are errors.
OUTCOMES = ("correct", "missed", "wrong", "multiple")


@dataclass(frozen=True)
class Span:
    """One repetition (or the last segment) of a file: its first and last frame number and its streamed frames."""

    index: int
    first_frame: int
    last_frame: int
    frames: int


@dataclass
class FileStream:
    """What streaming one file gave: the decisions and the ground truth seen on the way."""

    recording: mhomeges.Recording
    decisions: list[Decision]
    repetitions: list[Span]          # every segment but the last
    last: Span | None                # the last segment (the volunteer stopping the recording)
    frames: int = 0                  # frames streamed
    idle_frames: int = 0             # streamed frames in no segment of the file
    frame_period_s: float = mhomeges.FRAME_PERIOD_S
    enrolled: list[Span] = field(default_factory=list)  # repetitions taken for enrolment (not scored)

    @property
    def minutes(self) -> float:
        return self.frames * self.frame_period_s / 60.0


@dataclass
class FileScore:
    """:func:`score_file` of one file."""

    outcomes: list[str | None]       # per repetition; None: a gesture the bundle does not know
    answers: list[list[str]]         # the labels of the sent decisions overlapping each repetition
    false_commands: int = 0
    ignored_last: int = 0            # sent decisions overlapping only the last segment
    on_unknown: int = 0              # sent decisions overlapping a repetition of an unknown gesture
    verdicts: list[str] = field(default_factory=list)  # per sent decision: "rep N", "false command", "last segment"


def _overlaps(a: tuple[int, int], span: Span) -> bool:
    return a[0] <= span.last_frame and a[1] >= span.first_frame


def score_file(repetitions: Sequence[Span], last: Span | None, sent: Sequence[tuple[int, int, str]], truth: str,
               known: Iterable[str], daily: bool = False, enrolled: Sequence[Span] = ()) -> FileScore:
    """Score one file's sent decisions against its repetitions (module docstring).

    Parameters
    ----------
    repetitions
        The file's scored segments (all but the last), in frame numbers.
    last
        The file's last segment, or None.
    sent
        ``(first_frame, last_frame, label)`` of each sent decision's segment; closed intervals.
    truth
        The file's gesture.
    known
        The gestures the bundle knows; repetitions of others are not scored.
    daily
        A daily-motion file: every sent decision is a false command.
    enrolled
        Repetitions taken for enrolment (left out of ``repetitions``): decisions on them are not scored.
    """
    if daily:
        return FileScore([], [], false_commands=len(sent), verdicts=["false command"] * len(sent))
    known = set(known)
    score = FileScore([], [])
    for rep in repetitions:
        hits = [d[2] for d in sent if _overlaps(d[:2], rep)]
        score.answers.append(hits)
        if truth not in known:
            score.outcomes.append(None)
            score.on_unknown += len(hits)
        else:
            score.outcomes.append("missed" if not hits else "multiple" if len(hits) > 1
                                  else "correct" if hits[0] == truth else "wrong")
    for d in sent:
        reps = [r.index for r in repetitions if _overlaps(d[:2], r)]
        if reps:
            score.verdicts.append("rep " + ",".join(map(str, reps)))
        elif any(_overlaps(d[:2], r) for r in enrolled):
            score.verdicts.append("enrolment")
        elif last is not None and _overlaps(d[:2], last):
            score.ignored_last += 1
            score.verdicts.append("last segment")
        else:
            score.false_commands += 1
            score.verdicts.append("false command")
    return score


def resample_stream(items: Iterable[tuple[PointCloud, Any]], source_period_s: float, target_period_s: float
                    ) -> Iterator[tuple[PointCloud, Any]]:
    """The stream at ``target_period_s``: item ``j`` is the streamed frame nearest in time to
    ``j * target_period_s`` (points, frame number and truth unchanged), retimed to that time."""
    items = list(items)
    if not items:
        return
    n_out = int(np.floor((len(items) - 1) * source_period_s / target_period_s + 1e-9)) + 1
    src = np.minimum(np.rint(np.arange(n_out) * target_period_s / source_period_s).astype(int), len(items) - 1)
    t0 = items[0][0].timestamp
    for j, i in enumerate(src):
        frame, truth = items[i]
        yield dataclasses.replace(frame, timestamp=t0 + j * target_period_s), truth


def stream_recording(recording: mhomeges.Recording, new_recogniser: Callable[[float], Recogniser],
                     target_period_s: float | None = None) -> FileStream:
    """Stream one file as ``waveman serve --source mhomeges:FILE --fast`` does and keep its ground truth.

    Parameters
    ----------
    recording
        The file (:func:`waveman.io.mhomeges.scan` or :func:`~waveman.io.mhomeges.scan_daily`).
    new_recogniser
        Makes the file's fresh recogniser for a frame period (s); a per-session step (adaptation,
        enrolment) belongs here.
    target_period_s
        Resample the stream to this frame period (nearest frame) first; None streams it as recorded.
    """
    with open_source(f"mhomeges:{recording.path}", realtime=False) as src:
        items = src.frames_with_truth()
        period = src.frame_period_s
        if target_period_s is not None:
            items, period = resample_stream(items, period, target_period_s), target_period_s
        spans: dict[int, list[int]] = {}  # segment -> [first frame, last frame, streamed frames]
        counts = Counter()

        def seen(frame: PointCloud, truth: dict | None) -> None:
            counts["frames"] += 1
            if truth and truth.get("active"):
                s = spans.setdefault(truth["event"], [frame.frame_index, frame.frame_index, 0])
                s[0], s[1], s[2] = min(s[0], frame.frame_index), max(s[1], frame.frame_index), s[2] + 1
            else:
                counts["idle"] += 1

        result = run(items, new_recogniser(period), None, heartbeat_s=None, on_frame=seen)
    segs = [Span(i, *spans[i]) for i in sorted(spans)]
    return FileStream(recording, result.decisions, segs[:-1], segs[-1] if segs else None,
                      frames=counts["frames"], idle_frames=counts["idle"], frame_period_s=period)


def select(data: Path, distances: Sequence[float] | None, users: Sequence[str] | None
           ) -> tuple[list[mhomeges.Recording], list[mhomeges.Recording]]:
    """(gesture files, daily-motion files) under ``data`` of the wanted distances and users (None: all),
    matched as ``--mode instances`` matches them; ``distances`` do not filter the daily files (their
    distance is unknown). A folder with neither, or an empty selection, is an MHomeGesError."""
    daily = mhomeges.scan_daily(data) if data.is_dir() else []
    try:
        recs = mhomeges.scan(data)
    except mhomeges.MHomeGesError:
        if not daily:
            raise
        recs = []
    want_d = None if distances is None else {round(float(d), 3) for d in distances}
    want_u = None if users is None else {str(u).lstrip("Uu") for u in users}
    recs = [r for r in recs if (want_d is None or round(r.distance_m, 3) in want_d)
            and (want_u is None or r.user in want_u)]
    daily = [r for r in daily if want_u is None or r.user in want_u]
    if not recs and not daily:
        raise mhomeges.MHomeGesError(f"{data}: no recordings for distances="
                                     f"{None if want_d is None else sorted(want_d)} "
                                     f"users={None if want_u is None else sorted(want_u)}")
    return recs, daily


def _enrol(pipeline, recs: Sequence[mhomeges.Recording], k: int, gestures: Sequence[str], user: str):
    """(personal pipeline, {file: repetition indexes taken}, summary) of one participant enrolled with
    their first ``k`` usable repetitions of each gesture, from ``recs`` in order, each as the segment the
    runtime cuts from it (:class:`~waveman.io.import_cli.ServedCut`, as ``waveman collect`` records
    them; each file's last segment is never taken). A participant who lacks them keeps the base
    pipeline; the summary says why."""
    instances, labels, taken = [], [], {}
    cut = ServedCut()
    for g in gestures:
        need = k
        for r in (r for r in recs if r.gesture == g):
            for i, frames in cut.repetitions(r):
                # one segment per repetition; one the model cannot read would be recorded again
                if need and i not in taken.get(r.path, set()) and pipeline.featurize(frames).usable:
                    instances.append(frames)
                    labels.append(g)
                    taken.setdefault(r.path, set()).add(i)
                    need -= 1
            if not need:
                break
    try:
        personal = enroll_person(pipeline, instances, labels, user=user, min_reps=k)
    except EnrolmentError as exc:
        return pipeline, {}, {"enrolled": False, "reason": str(exc)}
    return personal, taken, {"enrolled": True, "repetitions": dict(Counter(labels))}


def _rate(count: int, minutes: float) -> float | None:
    return count / minutes if minutes > 0 else None


def evaluate_recording_streams(model: str | Path, data: str | Path, out: str | Path,
                               distances: Sequence[float] | None = None, users: Sequence[str] | None = None,
                               resample: bool = False, progress: bool = True, adapt: str = "none",
                               enroll: int = 0, adapt_config: AdaptConfig | None = None,
                               threshold: float | None = None) -> dict[str, Any]:
    """Stream every selected recording through the runtime and score its sent decisions.

    Parameters
    ----------
    model
        A ``.wvm`` bundle, served as ``waveman serve`` serves it (onnx backend, one thread).
    data
        A folder in the mHomeGes layout (``longGes_<d>m/<user>/point_*.csv[.gz]``, ``dailyRandom/``).
    out
        Folder for ``results.json``, ``report.md``, ``predictions.csv`` (one row per repetition)
        and ``decisions.csv`` (one row per decision).
    distances, users
        Only these distances (metres; gesture files only) / participants (``806`` or ``U806``).
    resample
        Resample the streams to the bundle's frame period when the two differ by more than
        :data:`~waveman.evaluate.recordings.MAX_PERIOD_MISMATCH` (otherwise that is refused).
    progress
        Draw a progress bar over the files.
    adapt
        ``"online"``: one online adapter per participant (module docstring); the bundle must be adaptive.
    adapt_config
        Its settings (default :class:`~waveman.runtime.adapt.AdaptConfig`, serve's).
    threshold
        The confidence threshold of the decisions (``serve --threshold``; default serve's).
    enroll
        K > 0: enrol each participant with their first K repetitions of every gesture first.

    Returns
    -------
    The ``results.json`` dict. Bad input (no bundle, no recordings, an empty selection, a
    frame-period mismatch) raises a ValueError before any file is streamed.
    """
    t_start = time.perf_counter()
    model, data, out = Path(model), Path(data), Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(20, "is a file, not a folder", str(out))
    if adapt not in ("none", "online"):
        raise ValueError(f"adapt: {adapt!r} is not one of none, online")
    if not (isinstance(enroll, int) and enroll >= 0):
        raise ValueError(f"--enroll: give a number of repetitions >= 0, got {enroll!r}")
    recs, daily = select(data, distances, users)
    if enroll and not recs:
        raise ValueError("--enroll: the selection has no gesture files to enrol from")
    pipeline = load_pipeline(model, threads=1, backend="onnx")
    if adapt == "online" and not pipeline.adaptive:
        raise ValueError(f"--adapt online: {model} reads absolute inputs (trained without session statistics); "
                         "train one with `waveman train --recipe real`")
    bundle_period, resampled, assumptions = check_frame_period(model, pipeline, mhomeges.FRAME_PERIOD_S, resample)
    seg_config = SegmentConfig.preset(SEGMENT_PRESET)
    decision_config = DecisionConfig() if threshold is None else DecisionConfig(confidence_threshold=threshold)
    known = set(pipeline.labels)
    adapt_config = adapt_config or AdaptConfig()
    out.mkdir(parents=True, exist_ok=True)

    streams: list[tuple[FileStream, FileScore]] = []
    enrolment: dict[str, dict[str, Any]] = {}
    files = sorted([*recs, *daily], key=lambda r: r.user)  # stable: each participant's files in their order
    user, pipe, adapter, taken = None, pipeline, None, {}
    for rec in bar(files, progress, desc="stream", unit="file"):
        if rec.user != user:  # a new participant: enrol, then a fresh adapter for all their files
            user, pipe, taken = rec.user, pipeline, {}
            if enroll:
                pipe, taken, enrolment[f"U{user}"] = _enrol(pipeline, [r for r in recs if r.user == user],
                                                            enroll, sorted(known), f"U{user}")
            adapter = OnlineAdapter(pipe, adapt_config, synchronous=True) if adapt == "online" else None

        def new_recogniser(frame_period_s: float) -> Recogniser:
            return Recogniser(pipe, frame_period_s, seg_config, decision_config, adapter)

        fs = stream_recording(rec, new_recogniser, bundle_period if resampled else None)
        held = taken.get(rec.path, set())
        if held:  # the enrolment repetitions are not scored
            fs.enrolled = [r for r in fs.repetitions if r.index in held]
            fs.repetitions = [r for r in fs.repetitions if r.index not in held]
        sent = [(d.segment.frames[0].frame_index, d.segment.frames[-1].frame_index, d.label)
                for d in fs.decisions if d.sent]
        streams.append((fs, score_file(fs.repetitions, fs.last, sent, rec.gesture, known,
                                       daily=rec.kind == "reject", enrolled=fs.enrolled)))

    _write_rows(out, streams)
    results = _results(streams, pipeline, model, data, distances, users, known)
    results.update({
        "runtime": {"segment_preset": SEGMENT_PRESET, "segment": dataclasses.asdict(seg_config),
                    "decision": dataclasses.asdict(decision_config), "backend": getattr(pipeline, "backend", None),
                    "paced": False, "recogniser": "one fresh per file",
                    "adapt": adapt if adapt == "none" else {"mode": adapt, **dataclasses.asdict(adapt_config),
                                                           "sessions": "one adapter per participant, files in order",
                                                           "updates": "synchronous"}},
        "enroll": {"k": enroll, "participants": enrolment} if enroll else None,
        "frame_period_s": {"recordings": mhomeges.FRAME_PERIOD_S, "bundle": bundle_period, "resampled": resampled,
                           "method": "nearest frame" if resampled else None},
        "assumptions": assumptions, "seconds": round(time.perf_counter() - t_start, 3)})
    _write_atomic(out / "results.json", json.dumps(results, indent=2) + "\n")
    _write_atomic(out / "report.md", report(results))
    return results


def _write_rows(out: Path, streams: Sequence[tuple[FileStream, FileScore]]) -> None:
    with open(out / ".predictions.csv.tmp", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["file", "participant", "distance_m", "repetition", "first_frame", "last_frame", "frames",
                    "truth", "answers", "outcome"])
        for fs, sc in streams:
            r = fs.recording
            for rep, outcome, answers in zip(fs.repetitions, sc.outcomes, sc.answers):
                w.writerow([r.path.name, f"U{r.user}", key(round(r.distance_m, 3)), rep.index, rep.first_frame,
                            rep.last_frame, rep.frames, r.gesture, ";".join(answers), outcome or "unknown gesture"])
    os.replace(out / ".predictions.csv.tmp", out / "predictions.csv")
    with open(out / ".decisions.csv.tmp", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["file", "first_frame", "last_frame", "frames", "predicted", "label", "confidence", "sent",
                    "reason", "verdict"])
        for fs, sc in streams:
            verdicts = iter(sc.verdicts)
            for d in fs.decisions:
                w.writerow([fs.recording.path.name, d.segment.frames[0].frame_index, d.segment.frames[-1].frame_index,
                            len(d.segment.frames), d.predicted, d.label, f"{d.confidence:.6f}", int(d.sent), d.reason,
                            next(verdicts) if d.sent else ""])
    os.replace(out / ".decisions.csv.tmp", out / "decisions.csv")


def _results(streams, pipeline, model: Path, data: Path, distances, users, known) -> dict[str, Any]:
    rows = [(fs.recording, o) for fs, sc in streams for o in sc.outcomes if o is not None]
    ok = np.array([o == "correct" for _, o in rows], bool)
    outcomes = Counter(o for _, o in rows)
    gesture = [(fs, sc) for fs, sc in streams if fs.recording.kind != "reject"]
    daily = [(fs, sc) for fs, sc in streams if fs.recording.kind == "reject"]
    unknown = Counter()
    for fs, _ in gesture:
        if fs.recording.gesture not in known:
            unknown[fs.recording.gesture] += len(fs.repetitions)
    minutes = {"streamed": sum(fs.minutes for fs, _ in streams), "gesture": sum(fs.minutes for fs, _ in gesture),
               "gesture_idle": sum(fs.idle_frames * fs.frame_period_s for fs, _ in gesture) / 60.0,
               "last_segment": sum(fs.last.frames * fs.frame_period_s for fs, _ in gesture if fs.last) / 60.0,
               "daily": sum(fs.minutes for fs, _ in daily)}
    false = {"gesture_idle": sum(sc.false_commands for _, sc in gesture),
             "daily": sum(sc.false_commands for _, sc in daily)}
    per_daily_user: dict[str, dict[str, Any]] = {}
    for fs, sc in daily:
        u = per_daily_user.setdefault(f"U{fs.recording.user}", {"false_commands": 0, "minutes": 0.0})
        u["false_commands"] += sc.false_commands
        u["minutes"] += fs.minutes
    for u in per_daily_user.values():
        u["per_min"] = _rate(u["false_commands"], u["minutes"])
    groups = {name: np.array([f(r) for r, _ in rows], dtype=object).astype(str) for name, f in (
        ("per_distance", lambda r: key(round(r.distance_m, 3))), ("per_user", lambda r: f"U{r.user}"),
        ("per_gesture", lambda r: r.gesture))}
    return {
        "mode": "stream", "accuracy": float(ok.mean()) if len(ok) else None, "n": int(len(ok)),
        **{name: _block(ok, g) for name, g in groups.items()},
        "outcomes": {k: outcomes[k] for k in OUTCOMES}, "errors": {k: outcomes[k] for k in OUTCOMES[1:]},
        "false_commands": false,
        "false_commands_per_min": {k: _rate(v, minutes[k]) for k, v in false.items()},
        "false_commands_per_daily_user": per_daily_user,
        "ignored_last_segment": sum(sc.ignored_last for _, sc in streams),
        "commands_on_unknown": sum(sc.on_unknown for _, sc in streams),
        "minutes": {k: round(v, 4) for k, v in minutes.items()},
        "files": {"gesture": len(gesture), "daily": len(daily)},
        "decisions": {"segments": sum(len(fs.decisions) for fs, _ in streams),
                      "sent": sum(sum(d.sent for d in fs.decisions) for fs, _ in streams),
                      "reasons": dict(Counter(d.reason for fs, _ in streams for d in fs.decisions))},
        "unknown_gestures": dict(sorted(unknown.items())), "n_unknown": int(sum(unknown.values())),
        "bundle": {"path": str(model), "sha256": _sha256(model), "classes": list(pipeline.classes)},
        "data": str(data),
        "selection": {"distances": None if distances is None else [float(d) for d in distances],
                      "users": None if users is None else [str(u) for u in users],
                      "unmatched": _unmatched([(fs.recording.distance_m, f"U{fs.recording.user}") for fs, _ in streams],
                                              distances, users)},
    }


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.1%}"


def _per_min(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f}/min"


def report(results: dict[str, Any]) -> str:
    """``report.md``: the figures of a stream-mode ``results.json``."""
    r = results
    fp, m, fc, rate = r["frame_period_s"], r["minutes"], r["false_commands"], r["false_commands_per_min"]
    dec = r["runtime"]["decision"]
    lines = ["# Bundle scored on recordings, streamed as the robot sees them", "",
             f"- bundle: `{r['bundle']['path']}` (sha256 {r['bundle']['sha256'][:16]}...)",
             f"- data: `{r['data']}`; distances {r['selection']['distances'] or 'all'}, "
             f"users {r['selection']['users'] or 'all'}"
             + "".join(f"; no recordings for {k} {v}" for k, v in r["selection"]["unmatched"].items() if v),
             f"- runtime: segmentation `{r['runtime']['segment_preset']}`, confidence threshold "
             f"{dec['confidence_threshold']:g}, cooldown {dec['cooldown_s']:g} s, "
             "unpaced, one fresh recogniser per file; adaptation "
             + ("none" if r["runtime"]["adapt"] == "none" else "online, one adapter per participant over their files")
             + ("" if not r.get("enroll") else
                f"; each participant enrolled with their first {r['enroll']['k']} repetitions of every gesture "
                f"({sum(v['enrolled'] for v in r['enroll']['participants'].values())} of "
                f"{len(r['enroll']['participants'])} enrolled; those repetitions not scored)"),
             f"- accuracy **{_pct(r['accuracy'])}** over {r['n']} repetitions (exactly one sent decision, the right "
             f"gesture); errors: missed {r['errors']['missed']}, wrong {r['errors']['wrong']}, "
             f"multiple {r['errors']['multiple']}",
             f"- false commands: {fc['gesture_idle']} in {m['gesture_idle']:.2f} min of the gesture files' idle time "
             f"({_per_min(rate['gesture_idle'])}); {fc['daily']} in {m['daily']:.2f} min of daily motion "
             f"({_per_min(rate['daily'])})",
             f"- streamed {m['streamed']:.2f} min ({r['files']['gesture']} gesture files, "
             f"{r['files']['daily']} daily); "
             f"{r['decisions']['segments']} segments, {r['decisions']['sent']} sent; "
             f"{r['ignored_last_segment']} sent in a file's last segment only (not scored)",
             f"- frame period: recordings {fp['recordings']:g} s, bundle "
             + ("not recorded" if fp["bundle"] is None else f"{fp['bundle']:g} s")
             + (" (resampled, nearest frame)" if fp["resampled"] else ""),
             "- unknown gestures (not scored): "
             + (", ".join(f"{k} {v}" for k, v in r["unknown_gestures"].items()) or "none")
             + f"; {r['commands_on_unknown']} decisions sent on them"]
    lines += [f"- assumption: {a}" for a in r["assumptions"]] + [""]
    for title, name in (("distance (m)", "per_distance"), ("participant", "per_user"), ("gesture", "per_gesture")):
        if r[name]:
            lines += [f"| {title} | accuracy | n |", "|---|---|---|"]
            lines += [f"| {k} | {v['accuracy']:.1%} | {v['n']} |" for k, v in r[name].items()] + [""]
    if r["false_commands_per_daily_user"]:
        lines += ["| daily motion of | false commands | minutes | per minute |", "|---|---|---|---|"]
        lines += [f"| {k} | {v['false_commands']} | {v['minutes']:.2f} | {_per_min(v['per_min'])} |"
                  for k, v in r["false_commands_per_daily_user"].items()] + [""]
    return "\n".join(lines) + "\n"


__all__ = ["OUTCOMES", "SEGMENT_PRESET", "FileScore", "FileStream", "Span", "evaluate_recording_streams",
           "report", "resample_stream", "score_file", "select", "stream_recording"]
