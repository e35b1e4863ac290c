"""Reader for the public mHomeGes recordings (TI IWR1443 point clouds, Liu et al., IMWUT 2020).

One CSV (plain or ``.gz``) holds many repetitions of one gesture by one person at one distance,
one row per detected point: ``Frame #,# Obj,X,Y,Z,Doppler,Intensity`` (metres, m/s, TI's
linear peak value). Repetitions are separated by runs of missing frame numbers (the volunteer
held still, so CFAR found nothing). Layout of a copy::

    longGes_<distance>m/<user>/point_<user>_<distance>m_<gesture>.csv.gz

The published files contain about 0.02 % corrupt rows (UART framing errors of the TI demo:
coordinates up to +-32 m, Doppler up to +-11666 m/s, intensity 65535 and other wrapped
16-bit values); they come in bursts that spoil whole frames, so a frame where many rows are
impossible is dropped whole and otherwise only the impossible rows go.

**The last segment of every file is not a repetition** (``drop_trailing``). It is the volunteer
walking up to the radar to stop the recording: about twice as long as the file's other segments,
with several times their points, nearer the radar than the folder's distance and moving in range
(docs/real-data.md).
So :func:`recording_samples` drops it. A file truncated by hand (the test fixtures) loses a real
repetition instead.
"""

from __future__ import annotations

import gzip
import io
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from ..labels import MHOMEGES_GESTURES
from ..progress import bar
from ..radar.config import RadarConfig
from ..radar.pointcloud import PointCloud
from .dataset import Sample, write_dataset

#: The ten arm gestures of mHomeGes, in label order (one definition, in ``waveman.labels``).
GESTURES: tuple[str, ...] = MHOMEGES_GESTURES

#: IWR1443 demo frame period of the recordings.
FRAME_PERIOD_S = 0.1

HEADER = ("Frame #", "# Obj", "X", "Y", "Z", "Doppler", "Intensity")

#: Physical bounds of a real detection; anything outside is a corrupt row. The radar looks
#: forward (y > 0) and the rooms are a few metres; the IWR1443 demo's unambiguous Doppler is
#: about +-5 m/s (quantised in ~0.356 m/s steps); intensity is a 16-bit value whose wrapped
#: negatives (>= 60000) only appear in corrupt bursts.
MAX_ABS_X_M = 6.0
MAX_Y_M = 8.0
MAX_ABS_Z_M = 6.0
MAX_ABS_DOPPLER_MPS = 5.5
MAX_INTENSITY = 60000.0
#: A frame in which more than this fraction of rows is impossible is a corrupt burst: drop it.
CORRUPT_FRAME_FRACTION = 0.2

_NAME = re.compile(r"^point_(?P<user>\d+)_(?P<dist>\d+(?:\.\d+)?)m_(?P<gesture>.*)\.csv(?:\.gz)?$")
_FOLDER = re.compile(r"^longGes_(?P<dist>\d+(?:\.\d+)?)m$")
#: The folder of unscripted daily motion (walking, small movements, piano playing): reject motions.
DAILY_FOLDER = "dailyRandom"
#: Label of a reject motion, as on the simulator's ``kind="reject"`` rows.
REJECT_LABEL = "none"
_DAILY_NAME = re.compile(r"^point_(?P<user>\d+)_[^_]*\.csv(?:\.gz)?$")


class MHomeGesError(ValueError):
    """A recording is missing, unreadable or not in the mHomeGes CSV format."""


def _read_table(path: Path) -> np.ndarray:
    if not path.exists():
        raise MHomeGesError(f"{path}: no such file")
    try:
        opener = gzip.open if path.suffix == ".gz" else open
        with opener(path, "rt", encoding="utf-8", newline="") as fh:
            text = fh.read()
    except (OSError, EOFError, UnicodeDecodeError) as exc:
        raise MHomeGesError(f"{path}: unreadable ({exc})") from None
    first, _, body = text.partition("\n")
    cols = tuple(c.strip() for c in first.strip().split(","))
    if cols != HEADER:
        raise MHomeGesError(f"{path}: header {first.strip()!r}, expected {','.join(HEADER)!r}")
    if not body.strip():
        return np.zeros((0, 7))
    try:
        table = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise MHomeGesError(f"{path}: malformed row ({exc})") from None
    if table.shape[1] != 7:
        raise MHomeGesError(f"{path}: {table.shape[1]} columns, expected 7")
    return table


def valid_rows(table: np.ndarray) -> np.ndarray:
    """Bool mask of rows whose values a real detection can have (see the module docstring)."""
    x, y, z, dop, inten = (table[:, i] for i in range(2, 7))
    ok = np.all(np.isfinite(table), axis=1)
    ok &= (np.abs(x) <= MAX_ABS_X_M) & (y >= 0) & (y <= MAX_Y_M) & (np.abs(z) <= MAX_ABS_Z_M)
    ok &= (np.abs(dop) <= MAX_ABS_DOPPLER_MPS) & (inten >= 0) & (inten < MAX_INTENSITY)
    return ok


def ghost_rows(table: np.ndarray) -> np.ndarray:
    """Rows with ``y == 0`` exactly: the TI demo clips ``y = sqrt(r^2 - x^2 - z^2)`` to 0 when an
    aliased angle puts the point outside the field of view (about 4 % of rows, mostly in
    frames at the demo's 64-point cap). They are not corrupt frames, just impossible points."""
    return table[:, 3] <= 0.0


def read_recording(path: str | Path) -> list[PointCloud]:
    """The frames of one recording that hold points, in frame order, corrupt rows removed.

    ``frame_index`` is the CSV's frame number, ``timestamp = frame_index * 0.1 s``; ``velocity``
    the Doppler (m/s), ``amplitude`` the intensity, ``snr`` its dB value. Frames where no
    point was detected are absent (that is how the file marks them); :func:`split_repetitions`
    restores the gaps inside a repetition.
    """
    path = Path(path)
    table = _read_table(path)
    if len(table) == 0:
        return []
    ok = valid_rows(table)
    ghost = ghost_rows(table)
    frame_no = table[:, 0].astype(np.int64)
    order = np.argsort(frame_no, kind="stable")
    table, ok, ghost, frame_no = table[order], ok[order], ghost[order], frame_no[order]
    starts = np.flatnonzero(np.r_[True, frame_no[1:] != frame_no[:-1]])
    ends = np.r_[starts[1:], len(frame_no)]
    frames: list[PointCloud] = []
    for a, b in zip(starts, ends):
        good = ok[a:b]
        if good.mean() < 1.0 - CORRUPT_FRAME_FRACTION or not good.any():
            continue
        rows = table[a:b][good & ~ghost[a:b]]
        if not len(rows):
            continue
        inten = rows[:, 6]
        fi = int(frame_no[a])
        frames.append(PointCloud.from_xyz(rows[:, 2], rows[:, 3], rows[:, 4], rows[:, 5], inten,
                                          snr=10.0 * np.log10(np.maximum(inten, 1.0)),
                                          frame_index=fi, timestamp=fi * FRAME_PERIOD_S))
    return frames


def split_repetitions(frames: Sequence[PointCloud], gap_frames: int = 10, min_frames: int = 5) -> list[list[PointCloud]]:
    """Cut a recording into gesture instances at runs of >= ``gap_frames`` missing frames.

    Shorter gaps inside an instance are filled with empty frames so the time axis of the
    instance is the radar's (one frame per 100 ms). Instances spanning fewer than
    ``min_frames`` frames are noise and are dropped.
    """
    if gap_frames < 1:
        raise ValueError(f"gap_frames must be >= 1, got {gap_frames}")
    if min_frames < 1:
        raise ValueError(f"min_frames must be >= 1, got {min_frames}")
    reps: list[list[PointCloud]] = []
    current: list[PointCloud] = []
    for f in frames:
        if current:
            missing = f.frame_index - current[-1].frame_index - 1
            if missing < 0:
                raise ValueError(f"frames out of order at frame_index {f.frame_index}")
            if missing >= gap_frames:
                reps.append(current)
                current = []
            else:
                for k in range(1, missing + 1):
                    fi = current[-1].frame_index + 1
                    current.append(PointCloud.empty(fi, fi * FRAME_PERIOD_S))
        current.append(f)
    if current:
        reps.append(current)
    return [r for r in reps if len(r) >= min_frames]


@dataclass(frozen=True)
class Recording:
    """One file of the index: who, where, which gesture."""

    path: Path
    user: str
    distance_m: float
    gesture: str
    kind: str = "gesture"  # "reject": a daily-motion file of dailyRandom/ (:func:`scan_daily`)


def parse_name(path: str | Path) -> tuple[str, float, str] | None:
    """(user, distance_m, gesture) from ``point_<user>_<d>m_<gesture>.csv[.gz]``; None if the name
    is not of that form or its gesture is not one of :data:`GESTURES` (misspelt, unnamed)."""
    m = _NAME.match(Path(path).name)
    if not m or m["gesture"] not in GESTURES:
        return None
    return m["user"], float(m["dist"]), m["gesture"]


def scan(root: str | Path) -> list[Recording]:
    """Index the gesture recordings under ``root`` (``longGes_<d>m/<user>/...``), sorted.

    Files whose gesture name is misspelt or missing (``circle]``, ``rotate``, ``..._.csv.gz``)
    or whose name disagrees with its folder are skipped, with one warning that counts them.
    """
    root = Path(root)
    if not root.is_dir():
        raise MHomeGesError(f"{root}: not a folder")
    found: list[Recording] = []
    skipped: list[str] = []
    for folder in sorted(root.iterdir()):
        fm = _FOLDER.match(folder.name)
        if not fm or not folder.is_dir():
            continue
        for path in sorted(folder.glob("*/point_*.csv*")):
            parsed = parse_name(path)
            if parsed is None or abs(parsed[1] - float(fm["dist"])) > 1e-6 or parsed[0] != path.parent.name:
                skipped.append(str(path.relative_to(root)))
                continue
            found.append(Recording(path, parsed[0], parsed[1], parsed[2]))
    if skipped:
        warnings.warn(f"mhomeges.scan({root}): skipped {len(skipped)} file(s) with a misspelt, missing or "
                      f"inconsistent gesture name, e.g. {skipped[:3]}", stacklevel=2)
    if not found:
        raise MHomeGesError(f"{root}: no mHomeGes recordings (longGes_<d>m/<user>/point_*.csv[.gz])")
    found.sort(key=lambda r: (r.distance_m, r.user, r.gesture))
    return found


def _matches(value, wanted) -> bool:
    return wanted is None or value in wanted


def recording_samples(rec: Recording, gap_frames: int = 10, min_frames: int = 5,
                      drop_trailing: bool = True, segments: list | None = None) -> list[Sample]:
    """The gesture instances of one recording as :class:`~waveman.io.dataset.Sample` objects.

    ``drop_trailing``: leave out the file's last segment, the volunteer walking to stop the
    recording (module docstring). ``repetition`` counts the segments kept, from 0.

    Meta columns follow the simulator's (``waveman.io.dataset``): ``participant`` is ``"U<user>"``,
    ``position`` the distance folder (``"2.55m"``), ``distance_m`` the folder's nominal distance
    (the person stood straight in front of the radar, so ``azimuth_deg = elevation_deg = 0`` are
    nominal too, not measured), ``fidelity = "real"``.

    ``segments``: the recording's samples as lists of frames (e.g. the runtime's own segments), in
    place of the cut at gaps. A daily-motion file's samples (``rec.kind == "reject"``) are reject
    motions (:func:`scan_daily`).
    """
    if segments is not None:
        reps = list(segments)
    else:
        reps = split_repetitions(read_recording(rec.path), gap_frames=gap_frames, min_frames=min_frames)
        if drop_trailing:
            reps = reps[:-1]
    reject = rec.kind == "reject"
    nominal = float("nan") if reject else 0.0  # nobody measured where a daily motion happened
    return [Sample(frames=r, meta={
        "participant": f"U{rec.user}", "gesture": rec.gesture, "label": REJECT_LABEL if reject else rec.gesture,
        "position": DAILY_FOLDER if reject else f"{rec.distance_m:g}m", "distance_m": float(rec.distance_m),
        "azimuth_deg": nominal, "elevation_deg": nominal, "posture": "standing", "repetition": i, "seed": 0,
        "fidelity": "real", "kind": rec.kind, "source": rec.path.name}) for i, r in enumerate(reps)]


def load_samples(root: str | Path, distances: Iterable[float] | None = None, users: Iterable[str] | None = None,
                 gestures: Iterable[str] | None = None, gap_frames: int = 10, min_frames: int = 5,
                 drop_trailing: bool = True, progress: bool = True) -> list[Sample]:
    """All gesture instances under ``root`` whose distance / user / gesture is wanted (None = all);
    the segmentation arguments are :func:`recording_samples`'.

    ``users`` accepts ``"806"`` or ``"U806"``; ``distances`` in metres (matched to 1 mm).
    """
    recs = scan(root)
    want_d = None if distances is None else [round(float(d), 3) for d in distances]
    want_u = None if users is None else {str(u).lstrip("Uu") for u in users}
    want_g = None if gestures is None else set(gestures)
    if want_g is not None and (bad := want_g - set(GESTURES)):
        raise ValueError(f"gestures: {sorted(bad)} are not mHomeGes gestures {list(GESTURES)}")
    recs = [r for r in recs if _matches(round(r.distance_m, 3), want_d) and _matches(r.user, want_u)
            and _matches(r.gesture, want_g)]
    if not recs:
        raise MHomeGesError(f"{root}: no recordings for distances={want_d} users={want_u} gestures={want_g}")
    out: list[Sample] = []
    for rec in bar(recs, progress, desc="mHomeGes", unit="file"):
        out.extend(recording_samples(rec, gap_frames=gap_frames, min_frames=min_frames, drop_trailing=drop_trailing))
    if not out:
        raise MHomeGesError(f"{root}: the {len(recs)} selected recordings hold no gesture instance of >= {min_frames} "
                            "frames" + (" besides their last segment, which is left out as the volunteer stopping the "
                                        "recording (drop_trailing=False keeps it)" if drop_trailing else ""))
    return out


def scan_daily(root: str | Path) -> list[Recording]:
    """Index the daily-motion files ``dailyRandom/point_<user>_<tag>.csv[.gz]`` under ``root``, by user.

    An absent folder gives ``[]``. Each is a :class:`Recording` of ``kind="reject"``, ``gesture``
    ``"dailyRandom"`` and ``distance_m`` NaN (the data set does not say where the person was);
    misnamed files are skipped with one warning that counts them.
    """
    folder = Path(root) / DAILY_FOLDER
    if not folder.is_dir():
        return []
    found, skipped = [], []
    for path in sorted(folder.glob("*.csv*")):
        m = _DAILY_NAME.match(path.name)
        if not m:
            skipped.append(path.name)
            continue
        found.append(Recording(path, m["user"], float("nan"), DAILY_FOLDER, kind="reject"))
    if skipped:
        warnings.warn(f"mhomeges.scan_daily({root}): skipped {len(skipped)} file(s) not named "
                      f"point_<user>_<tag>.csv[.gz], e.g. {skipped[:3]}", stacklevel=2)
    return sorted(found, key=lambda r: r.user)


def _user_ids(users: Iterable[str]) -> list[str]:
    ids = []
    for u in users:
        uid = str(u).strip().removeprefix("U").removeprefix("u")
        if not uid.isdigit():
            raise MHomeGesError(f"users: {u!r} is not a participant id like U804 or 804")
        ids.append(uid)
    return ids


def select_recordings(root: str | Path, distances: Iterable[float] | None = None,
                      users: Iterable[str] | None = None, gestures: Iterable[str] | None = None,
                      reject: bool = False) -> list[Recording]:
    """The recordings under ``root`` of the wanted distances, users and gestures (None = all), read
    from the file names only. A wanted distance or user the folder lacks is an error that lists
    what it has.

    Parameters
    ----------
    root
        The mHomeGes folder (``longGes_<d>m/<user>/...``, optionally ``dailyRandom/``).
    distances
        Distance folders in metres (matched to 1 mm); they do not filter the daily-motion files,
        whose distance is unknown.
    users
        Participants, ``"U804"`` or ``"804"``; they filter the daily-motion files too.
    gestures
        Gesture names of :data:`GESTURES`.
    reject
        Also the daily-motion files of ``dailyRandom/`` (:func:`scan_daily`), after the gestures.
    """
    recs = scan(root)
    daily = scan_daily(root) if reject else []
    have_d = sorted({round(r.distance_m, 3) for r in recs})
    have_u = sorted({r.user for r in [*recs, *daily]})
    want_d = None if distances is None else [round(float(d), 3) for d in distances]
    if want_d is not None and (bad := [d for d in want_d if d not in have_d]):
        raise MHomeGesError(f"{root}: no distance folder for {', '.join(f'{d:g}m' for d in bad)}; it has "
                            f"{', '.join(f'{d:g}m' for d in have_d)}")
    want_u = None if users is None else set(_user_ids(users))
    if want_u is not None and (bad := sorted(want_u - set(have_u))):
        raise MHomeGesError(f"{root}: no recordings of {', '.join('U' + u for u in bad)}; it has "
                            f"{', '.join('U' + u for u in have_u)}")
    want_g = None if gestures is None else set(gestures)
    if want_g is not None and (bad := want_g - set(GESTURES)):
        raise ValueError(f"gestures: {sorted(bad)} are not mHomeGes gestures {list(GESTURES)}")
    out = [r for r in recs if _matches(round(r.distance_m, 3), want_d) and _matches(r.user, want_u)
           and _matches(r.gesture, want_g)]
    out += [r for r in daily if _matches(r.user, want_u)]
    if not out:
        raise MHomeGesError(f"{root}: no recordings for distances={want_d} users={want_u} gestures={want_g}")
    return out


def check_out_path(out_path: str | Path, overwrite: bool = False) -> Path:
    """``out_path`` as a dataset file to write: its folder exists, it is no folder, and it exists only
    when ``overwrite``; otherwise a one-line ValueError."""
    out_path = Path(out_path)
    if out_path.is_dir():
        raise ValueError(f"{out_path}: is a folder, not a dataset file (.h5)")
    if not out_path.parent.is_dir():
        raise ValueError(f"{out_path}: its folder {out_path.parent} does not exist")
    if out_path.exists() and not overwrite:
        raise ValueError(f"{out_path}: exists; --force (overwrite=True) replaces it")
    return out_path


def convert(root: str | Path, out_path: str | Path, distances: Iterable[float] | None = None,
            users: Iterable[str] | None = None, gestures: Iterable[str] | None = None, reject: bool = True,
            gap_frames: int = 10, min_frames: int = 5, drop_trailing: bool = True, progress: bool = True,
            overwrite: bool = True, cut: Callable[[Recording], list] | None = None) -> Path:
    """Write the selected recordings as a WaveMan HDF5 dataset (readable by ``open_dataset``).

    The output path and the selection (:func:`select_recordings`) are checked before any recording
    is read; the file is written atomically (``waveman.io.dataset``), so an interrupted conversion
    leaves no file under ``out_path``. The radar is the ``iwr1443`` preset; frame times are the
    recordings' (``frame_index * FRAME_PERIOD_S``).

    Parameters
    ----------
    root, distances, users, gestures, reject
        What to convert (:func:`select_recordings`); ``reject`` adds the segments of
        ``dailyRandom/`` as reject motions (``kind="reject"``, label ``"none"``, position
        ``"dailyRandom"``, distance and angles NaN).
    out_path
        The ``.h5`` file to write.
    gap_frames, min_frames, drop_trailing
        Segmentation, as in :func:`recording_samples` (each file's last segment is left out by default).
    progress
        Draw a progress bar over the files.
    overwrite
        Replace an existing ``out_path``; otherwise it is an error.
    cut
        Cuts a recording into its samples (lists of frames), e.g. into the runtime's own segments;
        default: at its gaps (:func:`split_repetitions`, the last segment left out as ``drop_trailing``
        says). Its ``name`` is kept in the file's ``cut`` attribute.
    """
    out_path = check_out_path(out_path, overwrite)
    recs = select_recordings(root, distances=distances, users=users, gestures=gestures, reject=reject)
    samples: list[Sample] = []
    for rec in bar(recs, progress, desc="mHomeGes", unit="file"):
        samples.extend(recording_samples(rec, gap_frames=gap_frames, min_frames=min_frames,
                                         drop_trailing=drop_trailing, segments=None if cut is None else cut(rec)))
    if not samples:
        raise MHomeGesError(f"{root}: the {len(recs)} selected recordings hold no segment of >= {min_frames} frames"
                            + (" besides their last one, which is left out" if drop_trailing else ""))
    return write_dataset(out_path, samples, radar_config=RadarConfig.preset("iwr1443").to_dict(),
                         attrs={"source": "mHomeGes", "root": str(root), "gestures": list(GESTURES),
                                "frame_period_s": FRAME_PERIOD_S, "drop_trailing": bool(drop_trailing),
                                "gap_frames": int(gap_frames), "min_frames": int(min_frames),
                                "cut": "gaps" if cut is None else getattr(cut, "name", "custom")})
