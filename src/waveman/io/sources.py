"""Frame sources: one iterator interface over simulated, recorded and live radar frames.

``open_source(spec)`` with ``spec`` one of::

    sim:SCRIPT.toml        the simulator driven by a script of timed events (waveman.scene.script)
    replay:DATASET.h5      the samples of a WaveMan dataset, separated by quiet (empty) frames
    mhomeges:FILE.csv[.gz] a public mHomeGes recording (IWR1443, 10 frames/s)
    ti:CMD_PORT[,DATA_PORT] a TI mmWave board running the SDK demo (needs ``ti_cfg``)
    tlv:CAPTURE.bin        raw bytes recorded from a TI data port
    mcap:RECORDING.mcap    a ``serve --record`` recording (ROS 2 MCAP; waveman.io.mcap)

Each yields :class:`PointCloud` frames with ``timestamp`` set: seconds since the first frame
for simulated and recorded sources, Unix time of arrival for a live board. Recorded and
simulated sources are paced to ``frame_period_s`` when ``realtime`` is true and run as fast
as possible otherwise. :meth:`FrameSource.frames_with_truth` also yields the ground truth of
a frame where the source knows it (sim, replay, mhomeges), else None.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from ..configio import ConfigError
from ..radar.config import RadarConfig
from ..radar.pointcloud import PointCloud
from ..scene.script import load_script, stream
from . import mhomeges
from .dataset import open_dataset
from .mcap import read_mcap
from .ti import MAGIC, ParseStats, TIError, parse_stream, read_cfg
from .ti_board import TIBoard

SCHEMES = ("sim", "replay", "mhomeges", "ti", "tlv", "mcap")
#: Quiet time inserted between replayed samples, so a segmenter sees each one end.
REPLAY_GAP_S = 1.5
#: The paper's radar frame period, for a TLV capture without its .cfg.
DEFAULT_FRAME_PERIOD_S = 0.05
#: Longest run of missing mHomeGes frames restored as empty frames (longer pauses are cut).
MAX_FILLED_GAP_S = 5.0

Truth = dict[str, Any]
QUIET: Truth = {"event": None, "gesture": None, "motion": None, "active": False}


class FrameSource:
    """An iterable of PointCloud frames; ``frame_period_s``; ``close()``; a context manager."""

    def __init__(self, spec: str, frames: Callable[[], Iterator[tuple[PointCloud, Truth | None]]],
                 frame_period_s: float, *, realtime: bool, live: bool = False,
                 on_close: Callable[[], None] | None = None, radar_config=None, link=None):
        self.spec = spec
        #: a live board's :class:`~waveman.io.ti_board.LinkState` (up/down, lost frames), else None
        self.link = link
        #: the RadarConfig of the frames where the source knows it (sim, replay, mhomeges), else None
        self.radar_config = radar_config
        self.frame_period_s = float(frame_period_s)
        self.realtime = realtime
        self.live = live
        self._frames = frames
        self._on_close = on_close
        self.closed = False

    def frames_with_truth(self) -> Iterator[tuple[PointCloud, Truth | None]]:
        """(frame, ground truth or None) pairs, paced when ``realtime`` (live sources pace themselves)."""
        start = time.monotonic()
        for k, item in enumerate(self._frames()):
            if self.closed:
                return
            if self.realtime and not self.live:
                delay = start + k * self.frame_period_s - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            yield item

    def __iter__(self) -> Iterator[PointCloud]:
        for frame, _ in self.frames_with_truth():
            yield frame

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            if self._on_close is not None:
                self._on_close()

    def __enter__(self) -> "FrameSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"FrameSource({self.spec!r}, frame_period_s={self.frame_period_s:g})"


def _retime(frame: PointCloud, timestamp: float, frame_index: int | None = None) -> PointCloud:
    frame.timestamp = float(timestamp)
    if frame_index is not None:
        frame.frame_index = int(frame_index)
    return frame


def _existing(path: str, scheme: str) -> Path:
    if not path:
        raise ValueError(f"source {scheme}: needs a path ({scheme}:PATH)")
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"source {scheme}:{path}: no such file")
    return p


# --- sim: ----------------------------------------------------------------------------------

def _sim(spec: str, path: str, realtime: bool, seed: int | None, fidelity: str) -> FrameSource:
    script = load_script(_existing(path, "sim"))
    period = float(script.frame_period_s)

    def frames():
        rng = np.random.default_rng(seed) if seed is not None else None
        for k, (frame, truth) in enumerate(stream(script, fidelity=fidelity, rng=rng)):
            yield _retime(frame, k * period, k), dict(truth)

    return FrameSource(spec, frames, period, realtime=realtime, radar_config=script.radar_config)


# --- replay: -------------------------------------------------------------------------------

def _replay(spec: str, path: str, realtime: bool, gap_s: float = REPLAY_GAP_S) -> FrameSource:
    ds = open_dataset(_existing(path, "replay"))
    period = float(ds.radar_config.get("frame_period_s", DEFAULT_FRAME_PERIOD_S))
    gap = max(1, int(round(gap_s / period)))

    def frames():
        k = 0
        for _ in range(gap):
            yield _retime(PointCloud.empty(), k * period, k), dict(QUIET)
            k += 1
        for i in range(len(ds)):
            sample = ds[i]
            label = sample.meta.get("label", sample.meta.get("gesture"))
            reject = label in (None, "none")
            truth = {"event": i, "gesture": None if reject else label,
                     "motion": sample.meta.get("gesture") if reject else None, "active": True,
                     "position": sample.meta.get("position")}
            for f in sample.frames:
                yield _retime(f, k * period, k), dict(truth)
                k += 1
            for _ in range(gap):
                yield _retime(PointCloud.empty(), k * period, k), dict(QUIET)
                k += 1

    radar = None
    if ds.radar_config:
        try:
            radar = RadarConfig.from_dict(ds.radar_config)
        except (ConfigError, ValueError, TypeError):  # a partial config (e.g. only the frame period)
            radar = None
    return FrameSource(spec, frames, period, realtime=realtime, radar_config=radar)


# --- mhomeges: -----------------------------------------------------------------------------

def _mhomeges(spec: str, path: str, realtime: bool) -> FrameSource:
    p = _existing(path, "mhomeges")
    recorded = mhomeges.read_recording(p)
    period = mhomeges.FRAME_PERIOD_S
    parsed = mhomeges.parse_name(p)
    gesture = parsed[2] if parsed else None
    # ground truth: the repetitions as the reader splits them (runs of missing frames)
    active: dict[int, int] = {}
    for r, rep in enumerate(mhomeges.split_repetitions(recorded)):
        first, last = rep[0].frame_index, rep[-1].frame_index
        for fi in range(first, last + 1):
            active[fi] = r
    max_gap = int(round(MAX_FILLED_GAP_S / period))

    def frames():
        if not recorded:
            return
        k = 0
        prev = None
        for f in recorded:
            if prev is not None:
                # missing frame numbers are frames in which the radar detected nothing
                for fi in range(prev + 1, min(f.frame_index, prev + 1 + max_gap)):
                    yield _retime(PointCloud.empty(fi), k * period), _mh_truth(active, fi, gesture)
                    k += 1
            yield _retime(f, k * period), _mh_truth(active, f.frame_index, gesture)
            k += 1
            prev = f.frame_index

    return FrameSource(spec, frames, period, realtime=realtime, radar_config=RadarConfig.preset("iwr1443"))


def _mh_truth(active: dict[int, int], fi: int, gesture: str | None) -> Truth:
    r = active.get(fi)
    return {"event": r, "gesture": gesture if r is not None else None, "motion": None, "active": r is not None}


# --- tlv: and ti: --------------------------------------------------------------------------

#: File signatures of things that are not a TLV capture, for a clearer error.
_NOT_CAPTURES = {b"\x89HDF\r\n\x1a\n": "an HDF5 file (a WaveMan dataset is replayed with replay:)",
                 b"PK\x03\x04": "a zip archive (a .wvm model bundle?)", b"\x1f\x8b": "a gzip file"}
#: Bytes searched for the first magic word of a capture before it is called "not a capture".
MAGIC_SEARCH_BYTES = 1 << 20


def _ti_config(ti_cfg):
    if ti_cfg is None:
        return [], None
    return read_cfg(ti_cfg)


def _tlv_frames(chunks, chirp, spec: str, live: bool, link=None) -> Iterator[tuple[PointCloud, None]]:
    period = chirp.frame_period_s if chirp else DEFAULT_FRAME_PERIOD_S
    stats = ParseStats()
    first = None
    for tf in parse_stream(chunks, doppler=chirp.doppler if chirp else None, stats=stats):
        if tf.sdk_major < 3 and chirp is None:
            raise ValueError(f"source {spec}: SDK {tf.sdk_major}.x point format gives Doppler bins; "
                             "pass the radar's .cfg (--cfg) to convert them to m/s")
        if first is None:
            first = tf.frame_number
        if link is not None:
            link.frame(tf.frame_number)
        # a live board is stamped on arrival; a capture by its frame counter (lost packets keep time)
        t = time.time() if live else (tf.frame_number - first) * period
        yield tf.to_pointcloud(t), None
    if not live and first is None:
        raise ValueError(f"source {spec}: no valid frame in the capture ({stats.dropped_packets} packets dropped, "
                         f"reasons {stats.reasons or 'none'})")


def _check_capture(p: Path, spec: str) -> None:
    """A TLV capture starts (soon) with the demo's magic word; anything else is refused now."""
    if p.is_dir():
        raise ValueError(f"source {spec}: is a folder, not a capture file")
    try:
        with p.open("rb") as fh:
            head = fh.read(MAGIC_SEARCH_BYTES)
    except OSError as exc:
        raise ValueError(f"source {spec}: cannot read the capture ({exc.strerror or exc})") from None
    for signature, what in _NOT_CAPTURES.items():
        if head.startswith(signature):
            raise ValueError(f"source {spec}: not a TLV capture of a TI data port but {what}")
    if MAGIC not in head:
        raise ValueError(f"source {spec}: no TI magic word (02 01 04 03 06 05 08 07) in its first "
                         f"{min(len(head), MAGIC_SEARCH_BYTES)} bytes: not a capture of a TI data port")


def _tlv(spec: str, path: str, realtime: bool, ti_cfg) -> FrameSource:
    p = _existing(path, "tlv")
    _check_capture(p, spec)
    _, chirp = _ti_config(ti_cfg)

    def chunks():
        with p.open("rb") as fh:
            yield from iter(lambda: fh.read(4096), b"")

    return FrameSource(spec, lambda: _tlv_frames(chunks(), chirp, spec, live=False),
                       chirp.frame_period_s if chirp else DEFAULT_FRAME_PERIOD_S, realtime=realtime)


def default_data_port(cmd_port: str) -> str:
    """The demo's data UART is the next-numbered port: /dev/ttyUSB0 -> /dev/ttyUSB1, COM3 -> COM4."""
    m = re.match(r"^(.*?)(\d+)$", cmd_port)
    if not m:
        raise ValueError(f"source ti:{cmd_port}: give the data port too (ti:CMD_PORT,DATA_PORT)")
    return f"{m.group(1)}{int(m.group(2)) + 1}"


def _ti(spec: str, ports: str, ti_cfg, configure: bool = True) -> FrameSource:
    """A live board; ``configure`` False uses it as it is (already configured and streaming)."""
    if ti_cfg is None and configure:
        raise ValueError(f"source {spec}: a TI board needs its configuration (--cfg radar.cfg), "
                         "or --no-config for a board that is already configured")
    lines, chirp = _ti_config(ti_cfg)  # checked before any port is opened
    cmd_port, _, data_port = ports.partition(",")
    if not cmd_port:
        raise ValueError(f"source {spec}: expected ti:CMD_PORT[,DATA_PORT]")
    data_port = data_port or default_data_port(cmd_port)
    period = chirp.frame_period_s if chirp else DEFAULT_FRAME_PERIOD_S
    board = TIBoard(cmd_port, data_port, lines, configure=configure, source=str(ti_cfg), frame_period_s=period)
    try:
        board.open()
    except TIError:  # the board's answer to a line: the message names the .cfg and the line
        raise
    except ValueError as exc:
        raise ValueError(f"source {spec}: {exc}") from None
    return FrameSource(spec, lambda: _tlv_frames(board.chunks(), chirp, spec, live=True, link=board.link), period,
                       realtime=True, live=True, on_close=board.close, link=board.link)


def open_source(spec: str, *, realtime: bool = True, ti_cfg: str | Path | None = None,
                seed: int | None = None, fidelity: str = "fast", configure: bool = True) -> FrameSource:
    """The frame source named by ``spec`` (``SCHEME:PATH``, schemes in :data:`SCHEMES`).

    ``configure`` False (``--no-config``) uses a ``ti:`` board as it is: nothing is sent to it.
    """
    scheme, sep, rest = spec.partition(":")
    if not sep or scheme not in SCHEMES:
        raise ValueError(f"source {spec!r}: expected SCHEME:PATH with SCHEME one of {', '.join(SCHEMES)}")
    if scheme == "sim":
        return _sim(spec, rest, realtime, seed, fidelity)
    if scheme == "replay":
        return _replay(spec, rest, realtime)
    if scheme == "mhomeges":
        return _mhomeges(spec, rest, realtime)
    if scheme == "tlv":
        return _tlv(spec, rest, realtime, ti_cfg)
    if scheme == "mcap":
        return open_mcap(spec, _existing(rest, "mcap"), realtime)
    return _ti(spec, rest, ti_cfg, configure)


def open_mcap(spec: str, path: Path, realtime: bool, *, log=None) -> FrameSource:
    """The FrameSource of a ``serve --record`` MCAP recording (:func:`waveman.io.mcap.read_mcap`)."""
    frames, period = read_mcap(spec, path, log=log)
    return FrameSource(spec, frames, period, realtime=realtime)
