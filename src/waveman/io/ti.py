"""TI mmWave SDK out-of-box demo over UART: the data port's TLV stream and the .cfg sender.

Packet layout (facts in ``reference/ti_mmwave_uart.md``; all integers little-endian)::

    magic 02 01 04 03 06 05 08 07 | version | totalPacketLen | platform | frameNumber |
    timeCpuCycles | numDetectedObj | numTLVs | [subFrameNumber, absent on the IWR1443]
    then numTLVs x (uint32 type, uint32 payload length, payload), padded to 32 bytes.

Detected points (TLV 1): SDK >= 3 sends float32 (x, y, z, velocity) per point; SDK 1.x/2.x a
``(uint16 numObj, uint16 xyzQFormat)`` descriptor then (rangeIdx, dopplerIdx, peakVal, x, y, z)
int16 per object, coordinates in Q``xyzQFormat``. TLV 7 adds int16 snr and noise in 0.1 dB.

:func:`parse_stream` reads an iterable of byte chunks split anywhere. A serial line drops and
corrupts bytes, so the parser never raises on its input: a packet whose lengths do not add up,
or inside which the next magic word starts (it was truncated), is dropped and the parser
resynchronises on the next magic word. Its buffer never holds more than ``max_packet_bytes``
plus one read block.
"""

from __future__ import annotations

import math
import re
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import numpy as np

from ..radar.config import SPEED_OF_LIGHT
from ..radar.pointcloud import PointCloud
from .ti_cfg import check_cfg

#: The demo CLI's prompt, printed (without a newline) before each command it reads.
PROMPT = "mmwDemo:/>"
MAGIC = bytes((0x02, 0x01, 0x04, 0x03, 0x06, 0x05, 0x08, 0x07))
#: magic, version, totalPacketLen, platform, frameNumber, timeCpuCycles, numDetectedObj, numTLVs.
_HEADER = struct.Struct("<8s7I")
_TLV = struct.Struct("<2I")
HEADER_BYTES_1443 = _HEADER.size          # 36: the IWR1443 demo has no subFrameNumber
HEADER_BYTES = _HEADER.size + 4           # 40

TLV_DETECTED_POINTS = 1
TLV_SIDE_INFO = 7

#: Largest packet accepted; a larger totalPacketLen is corrupt. Heat maps of a 256-bin profile
#: fit comfortably (range-Doppler 256 x 64 x 2 B = 32 KiB).
MAX_PACKET_BYTES = 1 << 17
#: No demo sends more TLVs than this in one packet; more means the header is corrupt.
MAX_TLVS = 64
#: Chunks are consumed at most this many bytes at a time (bounds the buffer for huge chunks).
READ_BLOCK = 1 << 14

_SDK3_POINT = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("v", "<f4")])
_SDK2_POINT = np.dtype([("range_idx", "<u2"), ("doppler_idx", "<u2"), ("peak", "<u2"),
                        ("x", "<i2"), ("y", "<i2"), ("z", "<i2")])
_SIDE_INFO = np.dtype([("snr", "<i2"), ("noise", "<i2")])


class TIError(ValueError):
    """The radar board refused a configuration command or did not answer (a ValueError, so the
    CLI prints it as one line)."""


class TIConfigRejected(TIError):
    """The board answered an error to one .cfg line: ``line``, its ``line_number`` in the file
    and the board's ``reply`` are kept."""

    def __init__(self, source: str, line_number: int | None, line: str, reply: str):
        where = f"{source} line {line_number}" if line_number is not None else source
        super().__init__(f"{where}: the board answered {reply!r} to {line!r}")
        self.source, self.line_number, self.line, self.reply = source, line_number, line, reply


@dataclass(frozen=True)
class DopplerScale:
    """Converts SDK 1.x/2.x Doppler bin indices to m/s (the float format of SDK 3 needs none)."""

    num_doppler_bins: int
    doppler_resolution_mps: float

    def __post_init__(self) -> None:
        if self.num_doppler_bins < 1:
            raise ValueError(f"num_doppler_bins: must be >= 1, got {self.num_doppler_bins}")
        if not (self.doppler_resolution_mps > 0 and math.isfinite(self.doppler_resolution_mps)):
            raise ValueError(f"doppler_resolution_mps: must be positive, got {self.doppler_resolution_mps}")

    def velocity_mps(self, doppler_idx: np.ndarray) -> np.ndarray:
        """Signed velocity: indices at or above half the bins wrap to negative velocities."""
        idx = doppler_idx.astype(np.int64) % self.num_doppler_bins
        idx = np.where(idx >= self.num_doppler_bins // 2, idx - self.num_doppler_bins, idx)
        return (idx * self.doppler_resolution_mps).astype(np.float32)


@dataclass
class TIFrame:
    """One demo output packet: the detected points of one radar frame.

    ``points`` is float32 (N, 4): x, y, z (m, radar frame: x lateral, y boresight, z up) and
    radial velocity (m/s; NaN for SDK 2 data parsed without a :class:`DopplerScale`).
    ``snr``/``noise`` (dB, float32 (N,)) come from TLV 7 and are None without it; ``peak`` is
    SDK 2's linear peakVal (None for SDK 3).
    """

    frame_number: int
    points: np.ndarray
    snr: np.ndarray | None = None
    noise: np.ndarray | None = None
    peak: np.ndarray | None = None
    version: int = 0
    platform: int = 0
    subframe_number: int = 0
    time_cpu_cycles: int = 0

    @property
    def sdk_major(self) -> int:
        return self.version >> 24

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def to_pointcloud(self, timestamp: float = 0.0):
        """The frame as a :class:`~waveman.radar.pointcloud.PointCloud`.

        amplitude: linear ``10^(snr/20)`` when TLV 7 is present, else SDK 2's peakVal, else 1;
        snr: TLV 7's dB value, else 0.
        """
        p = self.points
        if self.snr is not None:
            amplitude = np.power(10.0, self.snr.astype(np.float64) / 20.0)
        elif self.peak is not None:
            amplitude = self.peak
        else:
            amplitude = np.ones(len(p), np.float32)
        return PointCloud.from_xyz(p[:, 0], p[:, 1], p[:, 2], p[:, 3], amplitude, snr=self.snr,
                                   frame_index=self.frame_number, timestamp=timestamp)


@dataclass
class ParseStats:
    """Counters of :func:`parse_stream`: what a noisy line cost."""

    frames: int = 0
    dropped_packets: int = 0
    skipped_bytes: int = 0
    reasons: dict[str, int] = field(default_factory=dict)

    def drop(self, reason: str) -> None:
        self.dropped_packets += 1
        self.reasons[reason] = self.reasons.get(reason, 0) + 1


def header_bytes(platform: int) -> int:
    """36 for the IWR1443 demo (no subFrameNumber), 40 otherwise."""
    return HEADER_BYTES_1443 if (platform & 0xFFFF) == 0x1443 else HEADER_BYTES


def _decode_packet(pkt: bytes, doppler: DopplerScale | None) -> TIFrame | str:
    """A TIFrame, or the reason (str) the packet is inconsistent."""
    _, version, total, platform, frame_number, cycles, num_obj, num_tlvs = _HEADER.unpack_from(pkt, 0)
    hlen = header_bytes(platform)
    subframe = struct.unpack_from("<I", pkt, _HEADER.size)[0] if hlen == HEADER_BYTES else 0
    major = version >> 24
    if not 1 <= major <= 15:
        return "version"
    if num_tlvs > MAX_TLVS:
        return "num_tlvs"
    tlvs: dict[int, memoryview] = {}
    view = memoryview(pkt)
    off = hlen
    for _ in range(num_tlvs):
        if off + _TLV.size > total:
            return "tlv_header"
        ttype, tlen = _TLV.unpack_from(pkt, off)
        off += _TLV.size
        if tlen > total - off:
            return "tlv_length"
        tlvs.setdefault(ttype, view[off:off + tlen])
        off += tlen

    points = np.zeros((0, 4), np.float32)
    peak = None
    body = tlvs.get(TLV_DETECTED_POINTS)
    if body is not None:
        if major >= 3:
            if len(body) % _SDK3_POINT.itemsize or len(body) // _SDK3_POINT.itemsize != num_obj:
                return "points_length"
            rec = np.frombuffer(body, _SDK3_POINT)
            points = np.stack([rec["x"], rec["y"], rec["z"], rec["v"]], axis=1).astype(np.float32)
        else:
            if len(body) < 4:
                return "points_length"
            n, q = struct.unpack_from("<2H", body, 0)
            if q > 15 or len(body) != 4 + n * _SDK2_POINT.itemsize:
                return "points_length"
            rec = np.frombuffer(body, _SDK2_POINT, count=n, offset=4)
            scale = np.float32(1.0 / (1 << q))
            v = doppler.velocity_mps(rec["doppler_idx"]) if doppler else np.full(n, np.nan, np.float32)
            points = np.stack([rec["x"] * scale, rec["y"] * scale, rec["z"] * scale, v], axis=1).astype(np.float32)
            peak = rec["peak"].astype(np.float32)
    elif num_obj and major >= 3:
        return "points_missing"

    snr = noise = None
    side = tlvs.get(TLV_SIDE_INFO)
    if side is not None:
        if len(side) != len(points) * _SIDE_INFO.itemsize:
            return "side_info_length"
        rec = np.frombuffer(side, _SIDE_INFO)
        snr = rec["snr"].astype(np.float32) * np.float32(0.1)
        noise = rec["noise"].astype(np.float32) * np.float32(0.1)
    return TIFrame(frame_number=int(frame_number), points=points, snr=snr, noise=noise, peak=peak,
                   version=int(version), platform=int(platform), subframe_number=int(subframe),
                   time_cpu_cycles=int(cycles))


def parse_stream(chunks: Iterable[bytes], *, doppler: DopplerScale | None = None,
                 max_packet_bytes: int = MAX_PACKET_BYTES, stats: ParseStats | None = None) -> Iterator[TIFrame]:
    """Frames of a raw data-port byte stream given as chunks split anywhere.

    Never raises on bad bytes: garbage is skipped up to the next magic word, an inconsistent
    or truncated packet is dropped (counted in ``stats``). ``doppler`` converts SDK 2 Doppler
    indices to m/s; without it their velocity is NaN.
    """
    stats = stats if stats is not None else ParseStats()
    buf = bytearray()
    pos = 0  # start of the unparsed bytes in buf; compacted lazily so a byte is copied O(1) times

    def feed() -> Iterator[bytes]:
        for chunk in chunks:
            if not chunk:
                continue
            mv = memoryview(chunk)
            for i in range(0, len(mv), READ_BLOCK):
                yield mv[i:i + READ_BLOCK]

    for block in feed():
        if pos > READ_BLOCK:
            del buf[:pos]
            pos = 0
        buf += block
        while True:
            start = buf.find(MAGIC, pos)
            if start < 0:
                # keep a tail that may be the beginning of a magic word split across chunks
                keep = max(pos, len(buf) - (len(MAGIC) - 1))
                stats.skipped_bytes += keep - pos
                pos = keep
                break
            stats.skipped_bytes += start - pos
            pos = start
            if len(buf) - pos < _HEADER.size:
                break
            total, platform = _HEADER.unpack_from(buf, pos)[2:4]
            if total < header_bytes(platform) or total > max_packet_bytes:
                stats.drop("packet_length")
                pos += 1
                continue
            # the next magic word inside this packet means it was cut short: resync there
            nxt = buf.find(MAGIC, pos + 1, pos + total)
            if nxt >= 0:
                stats.drop("truncated")
                stats.skipped_bytes += nxt - pos
                pos = nxt
                continue
            if len(buf) - pos < total:
                break  # wait for the rest of the packet
            result = _decode_packet(bytes(buf[pos:pos + total]), doppler)
            if isinstance(result, str):
                stats.drop(result)
                pos += 1
                continue
            pos += total
            stats.frames += 1
            yield result


# --- building packets (tests, simulators of a board, capture tools) ------------------------

def build_packet(frame_number: int, points: np.ndarray, *, sdk: int = 3, platform: int = 0xA6843,
                 snr_db: Sequence[float] | None = None, noise_db: Sequence[float] | None = None,
                 xyz_q_format: int = 9, doppler_idx: Sequence[int] | None = None,
                 extra_tlvs: Sequence[tuple[int, bytes]] = (), pad_to: int = 32) -> bytes:
    """One demo packet in the byte layout of the reference (the inverse of the parser).

    ``points`` (N, 4) x, y, z, velocity. For ``sdk`` < 3 the coordinates are quantised to
    Q``xyz_q_format`` and ``doppler_idx`` (uint16, wrapped) replaces the velocity.
    """
    pts = np.asarray(points, np.float64).reshape(-1, 4)
    n = len(pts)
    tlvs: list[tuple[int, bytes]] = []
    if n:
        if sdk >= 3:
            payload = pts.astype("<f4").tobytes()
        else:
            rec = np.zeros(n, _SDK2_POINT)
            rec["doppler_idx"] = np.asarray(doppler_idx if doppler_idx is not None else np.zeros(n), np.int64) % 65536
            rec["peak"] = 1000
            s = float(1 << xyz_q_format)
            for k, c in enumerate("xyz"):
                rec[c] = np.round(pts[:, k] * s).astype(np.int16)
            payload = struct.pack("<2H", n, xyz_q_format) + rec.tobytes()
        tlvs.append((TLV_DETECTED_POINTS, payload))
    if snr_db is not None:
        side = np.zeros(n, _SIDE_INFO)
        side["snr"] = np.round(np.asarray(snr_db) * 10)
        side["noise"] = np.round(np.asarray(noise_db if noise_db is not None else np.zeros(n)) * 10)
        tlvs.append((TLV_SIDE_INFO, side.tobytes()))
    tlvs.extend(extra_tlvs)
    body = b"".join(_TLV.pack(t, len(p)) + p for t, p in tlvs)
    hlen = header_bytes(platform)
    total = hlen + len(body)
    total += (-total) % pad_to if pad_to else 0
    version = (sdk << 24) | (2 << 16 if sdk < 3 else 5 << 16)
    head = _HEADER.pack(MAGIC, version, total, platform, frame_number, 0, n, len(tlvs))
    if hlen == HEADER_BYTES:
        head += struct.pack("<I", 0)
    return (head + body).ljust(total, b"\0")


# --- the .cfg file and the command port ----------------------------------------------------

@dataclass(frozen=True)
class TIChirpConfig:
    """What the parser and the runtime need from a demo .cfg: frame period and Doppler scale."""

    frame_period_s: float
    start_frequency_hz: float
    chirp_time_s: float          # idle + ramp end time of one chirp
    chirps_per_loop: int         # TDM: one chirp per TX in each loop
    num_loops: int

    @property
    def num_doppler_bins(self) -> int:
        """The demo's Doppler FFT size: numLoops rounded up to a power of two."""
        return 1 << max(0, (self.num_loops - 1).bit_length())

    @property
    def doppler_resolution_mps(self) -> float:
        """``dv = lambda / (2 N_doppler T_loop)``, T_loop = chirps_per_loop x chirp time."""
        wavelength = SPEED_OF_LIGHT / self.start_frequency_hz
        return wavelength / (2.0 * self.num_doppler_bins * self.chirps_per_loop * self.chirp_time_s)

    @property
    def doppler(self) -> DopplerScale:
        return DopplerScale(self.num_doppler_bins, self.doppler_resolution_mps)


def config_lines(text: str) -> list[str]:
    """The command lines of a .cfg: comments (``%``) and blank lines removed."""
    lines = []
    for raw in text.splitlines():
        line = raw.split("%", 1)[0].strip()
        if line:
            lines.append(line)
    return lines


def parse_cfg(text: str, source: str = "cfg") -> TIChirpConfig:
    """Frame period and Doppler scale from the ``profileCfg`` and ``frameCfg`` lines of a .cfg."""
    profile = frame = None
    for line in config_lines(text):
        words = re.split(r"\s+", line)
        try:
            if words[0] == "profileCfg":
                vals = [float(w) for w in words[1:]]
                if len(vals) < 14:
                    raise ValueError
                # id, startFreq GHz, idleTime us, adcStartTime us, rampEndTime us, ...
                profile = (vals[1] * 1e9, (vals[2] + vals[4]) * 1e-6)
            elif words[0] == "frameCfg":
                vals = [float(w) for w in words[1:]]
                if len(vals) < 5:
                    raise ValueError
                # chirpStartIdx, chirpEndIdx, numLoops, numFrames, framePeriodicity ms, ...
                frame = (int(vals[1]) - int(vals[0]) + 1, int(vals[2]), vals[4] * 1e-3)
        except (ValueError, IndexError):
            raise ValueError(f"{source}: malformed {words[0]} line {line!r}") from None
    if profile is None:
        raise ValueError(f"{source}: no profileCfg line")
    if frame is None:
        raise ValueError(f"{source}: no frameCfg line")
    f0, tc = profile
    chirps, loops, period = frame
    if f0 <= 0 or tc <= 0 or chirps < 1 or loops < 1 or period <= 0:
        raise ValueError(f"{source}: impossible profileCfg/frameCfg values "
                         f"(startFreq {f0:g} Hz, chirp {tc:g} s, {chirps} chirps, {loops} loops, period {period:g} s)")
    return TIChirpConfig(frame_period_s=period, start_frequency_hz=f0, chirp_time_s=tc,
                         chirps_per_loop=chirps, num_loops=loops)


def read_cfg(path: str | Path, board: str | None = None) -> tuple[list[tuple[int, str]], TIChirpConfig]:
    """Numbered command lines and derived configuration of a .cfg file, checked before anything is
    sent (:func:`waveman.io.ti_cfg.check_cfg`: commands, argument counts, the SDK's ranges)."""
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{p}: is a folder, not a .cfg file")
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise FileNotFoundError(f"{p}: no such .cfg file") from None
    except OSError as exc:
        raise ValueError(f"{p}: cannot read the .cfg file ({exc.strerror or exc})") from None
    lines = check_cfg(text, str(p), board)
    return lines, parse_cfg(text, str(p))


def send_config(port, lines: Iterable[str | tuple[int, str]], *, timeout_s: float = 2.0, clock=time.monotonic,
                source: str = "cfg") -> list[str]:
    """Send .cfg command lines over the command UART and wait for each ``Done``.

    Parameters
    ----------
    port : an open pyserial ``Serial`` (or anything with ``write`` and ``readline``).
    lines : command lines, or ``(line number, line)`` pairs (:func:`read_cfg`) so that an error
        names the line of the file.
    timeout_s : how long the board may take to answer one line.
    source : the file's name in messages.

    Raises :class:`TIConfigRejected` (the line, its number, the board's answer) when the board
    answers an error, :class:`TIError` when it stays silent. The demo's prompt
    (``mmwDemo:/>``) before an echo or an answer is ignored.
    """
    replies = []
    for item in lines:
        number, line = item if isinstance(item, tuple) else (None, item)
        port.write((line + "\n").encode("ascii", errors="replace"))
        deadline = clock() + timeout_s
        while True:
            reply = port.readline().decode("ascii", errors="replace").replace(PROMPT, "").strip()
            if reply:
                replies.append(reply)
            low = reply.lower()
            if low.startswith("done"):  # "Ignored: ..." lines are followed by Done too
                break
            if low.startswith("error") or "not recognized" in low or " error" in low:
                raise TIConfigRejected(source, number, line, reply)
            if clock() > deadline:
                where = f"{source} line {number}" if number is not None else source
                raise TIError(f"{where}: the board did not answer {line!r} within {timeout_s:g} s "
                              "(is this the command port, and is the demo running?)")
    return replies
