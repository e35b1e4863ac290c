"""TI mmWave UART TLV parser: packets built byte by byte from reference/ti_mmwave_uart.md."""

from __future__ import annotations

import struct
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from waveman.io.ti import (DopplerScale, ParseStats, TIError, build_packet, config_lines, parse_cfg,
                           parse_stream, send_config)

MAGIC_BYTES = b"\x02\x01\x04\x03\x06\x05\x08\x07"


def packet(frame: int, tlvs: list[tuple[int, bytes]], *, version: int, platform: int, num_obj: int) -> bytes:
    """A packet written straight from the reference table (independent of the module's builder)."""
    short = (platform & 0xFFFF) == 0x1443
    hlen = 36 if short else 40
    body = b"".join(struct.pack("<II", t, len(p)) + p for t, p in tlvs)
    total = hlen + len(body)
    total += (-total) % 32
    head = MAGIC_BYTES + struct.pack("<7I", version, total, platform, frame, 123456, num_obj, len(tlvs))
    if not short:
        head += struct.pack("<I", 0)
    return (head + body).ljust(total, b"\0")


def sdk3(frame: int, pts: np.ndarray, snr=None, noise=None, platform=0xA6843) -> bytes:
    tlvs = [(1, b"".join(struct.pack("<4f", *p) for p in pts))] if len(pts) else []
    if snr is not None:
        tlvs.append((7, b"".join(struct.pack("<hh", int(round(s * 10)), int(round(n * 10))) for s, n in zip(snr, noise))))
    tlvs.append((2, struct.pack("<4H", 1, 2, 3, 4)))  # a range profile the parser must skip
    return packet(frame, tlvs, version=0x03050004, platform=platform, num_obj=len(pts))


def sdk2(frame: int, objs: list[tuple[int, int, int, float, float, float]], q: int = 9, platform=0xA1443) -> bytes:
    """objs: (rangeIdx, dopplerIdx uint16, peakVal, x, y, z) with x, y, z in metres."""
    body = struct.pack("<HH", len(objs), q) + b"".join(
        struct.pack("<HHHhhh", r, d, pk, round(x * 2 ** q), round(y * 2 ** q), round(z * 2 ** q))
        for r, d, pk, x, y, z in objs)
    return packet(frame, [(1, body)], version=0x01020000, platform=platform, num_obj=len(objs))


PTS = np.array([[0.25, 1.5, -0.125, 0.75], [-1.0, 3.25, 0.5, -2.0], [0.0, 0.8, 0.0, 0.0]], np.float32)


def test_sdk3_points_and_side_info():
    snr, noise = [12.3, 25.0, 7.1], [50.2, 48.0, 51.1]
    frames = list(parse_stream([sdk3(42, PTS, snr, noise)]))
    assert len(frames) == 1
    f = frames[0]
    assert f.frame_number == 42 and f.sdk_major == 3
    np.testing.assert_array_equal(f.points, PTS)
    np.testing.assert_allclose(f.snr, snr, atol=0.051)
    np.testing.assert_allclose(f.noise, noise, atol=0.051)
    assert f.points.dtype == np.float32 and f.points.shape == (3, 4)


def test_sdk3_without_side_info_and_empty_frame():
    frames = list(parse_stream([sdk3(1, PTS), sdk3(2, PTS[:0])]))
    assert [f.frame_number for f in frames] == [1, 2]
    assert frames[0].snr is None and frames[0].noise is None
    assert frames[1].points.shape == (0, 4)


def test_sdk2_q_format_and_signed_doppler_on_1443_short_header():
    scale = DopplerScale(num_doppler_bins=16, doppler_resolution_mps=0.125)
    objs = [(10, 3, 900, 0.5, 1.25, -0.25), (20, 13, 700, -0.75, 2.0, 0.125)]  # 13 -> 13 - 16 = -3
    frames = list(parse_stream([sdk2(7, objs)], doppler=scale))
    assert len(frames) == 1
    f = frames[0]
    assert f.platform == 0xA1443 and f.frame_number == 7
    np.testing.assert_allclose(f.points[:, :3], [[0.5, 1.25, -0.25], [-0.75, 2.0, 0.125]], atol=2 ** -9)
    np.testing.assert_allclose(f.points[:, 3], [3 * 0.125, -3 * 0.125])
    np.testing.assert_array_equal(f.peak, [900, 700])


def test_sdk2_on_40_byte_header_platform():
    objs = [(5, 0, 100, 0.1, 1.0, 0.0)]
    f = next(parse_stream([sdk2(3, objs, q=7, platform=0xA1642)], doppler=DopplerScale(32, 0.1)))
    assert f.platform == 0xA1642
    np.testing.assert_allclose(f.points[0], [0.1, 1.0, 0.0, 0.0], atol=2 ** -7)


def test_sdk2_without_scale_has_nan_velocity():
    f = next(parse_stream([sdk2(1, [(1, 2, 3, 0.5, 1.0, 0.0)])]))
    assert np.isnan(f.points[0, 3]) and np.isfinite(f.points[0, :3]).all()


def test_builder_matches_reference_layout():
    assert build_packet(42, PTS, snr_db=[1, 2, 3], noise_db=[4, 5, 6], extra_tlvs=[(2, struct.pack("<4H", 1, 2, 3, 4))]) \
        [:8] == MAGIC_BYTES
    ref = sdk3(42, PTS)
    ours = build_packet(42, PTS, extra_tlvs=[(2, struct.pack("<4H", 1, 2, 3, 4))])
    # identical but for the version's minor/build bytes (8:12) and timeCpuCycles (24:28)
    assert len(ref) == len(ours) and len(ref) % 32 == 0
    assert ref[:8] == ours[:8] and ref[11] == ours[11] == 3
    assert ref[12:24] == ours[12:24] and ref[28:] == ours[28:]


def stream_bytes(n: int = 12) -> tuple[bytes, list[int]]:
    rng = np.random.default_rng(0)
    parts, numbers = [], []
    for k in range(n):
        pts = rng.normal(size=(rng.integers(0, 20), 4)).astype(np.float32)
        parts.append(sdk3(100 + k, pts, snr=np.full(len(pts), 10.0), noise=np.full(len(pts), 40.0)))
        numbers.append(100 + k)
    return b"".join(parts), numbers


@pytest.mark.parametrize("size", [1, 3, 7, 8, 9, 31, 64, 1000, 1 << 20])
def test_chunks_split_anywhere(size):
    data, numbers = stream_bytes()
    chunks = [data[i:i + size] for i in range(0, len(data), size)]
    assert [f.frame_number for f in parse_stream(chunks)] == numbers


def test_random_split_points():
    data, numbers = stream_bytes()
    rng = np.random.default_rng(1)
    cuts = np.sort(rng.choice(len(data), 40, replace=False))
    chunks = [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)])]
    assert [f.frame_number for f in parse_stream(chunks)] == numbers


def test_garbage_between_packets_and_magic_split_across_chunks():
    a, b = sdk3(1, PTS), sdk3(2, PTS)
    garbage = b"\x00\xff" * 37 + MAGIC_BYTES[:5] + b"\x13\x37" + MAGIC_BYTES[:3]
    data = b"noise" + a + garbage + b
    stats = ParseStats()
    got = [f.frame_number for f in parse_stream([data[i:i + 5] for i in range(0, len(data), 5)], stats=stats)]
    assert got == [1, 2]
    assert stats.skipped_bytes == len(b"noise") + len(garbage)


def test_truncated_packet_is_dropped_and_the_next_one_recovered():
    a, b, c = sdk3(1, PTS), sdk3(2, PTS), sdk3(3, PTS)
    stats = ParseStats()
    got = [f.frame_number for f in parse_stream([a[:-20] + b + c[:50] + c], stats=stats)]
    assert got == [2, 3]
    assert stats.reasons.get("truncated") == 2


def test_inconsistent_lengths_are_dropped_not_raised():
    good = sdk3(5, PTS)
    bad_total = bytearray(sdk3(1, PTS)); bad_total[12:16] = struct.pack("<I", 10)  # shorter than a header
    bad_tlv = bytearray(sdk3(2, PTS)); bad_tlv[44:48] = struct.pack("<I", 10_000)  # TLV longer than packet
    bad_nobj = bytearray(sdk3(3, PTS)); bad_nobj[28:32] = struct.pack("<I", 5)     # numDetectedObj != TLV
    stats = ParseStats()
    got = [f.frame_number for f in parse_stream([bytes(bad_total) + bytes(bad_tlv) + bytes(bad_nobj) + good], stats=stats)]
    assert got == [5]
    assert stats.dropped_packets >= 3


def test_huge_declared_length_does_not_stall_the_stream():
    bogus = bytearray(sdk3(1, PTS)); bogus[12:16] = struct.pack("<I", 1 << 30)
    assert [f.frame_number for f in parse_stream([bytes(bogus), sdk3(2, PTS)])] == [2]


def test_to_pointcloud_derives_geometry():
    f = next(parse_stream([sdk3(9, PTS, snr=[20.0, 10.0, 0.0], noise=[0, 0, 0])]))
    pc = f.to_pointcloud(timestamp=1.5)
    np.testing.assert_allclose(pc.range, np.linalg.norm(PTS[:, :3], axis=1), rtol=1e-6)
    np.testing.assert_allclose(pc.azimuth, np.arctan2(PTS[:, 0], PTS[:, 1]), rtol=1e-6)
    np.testing.assert_allclose(pc.amplitude, [10.0, 10 ** 0.5, 1.0], rtol=1e-5)
    assert pc.frame_index == 9 and pc.timestamp == 1.5


# --- fuzz ------------------------------------------------------------------------------------

VALID, _ = stream_bytes(4)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=4096), st.integers(1, 600))
def test_fuzz_random_bytes_never_raise(data, size):
    chunks = [data[i:i + size] for i in range(0, len(data), size)]
    for f in parse_stream(chunks):
        assert f.points.ndim == 2 and f.points.shape[1] == 4


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, len(VALID) - 1), st.integers(0, 255)), max_size=30),
       st.lists(st.integers(0, len(VALID)), max_size=4), st.integers(1, 300))
def test_fuzz_mutated_stream(flips, deletions, size):
    data = bytearray(VALID)
    for pos, val in flips:
        data[pos] = val
    for d in sorted(deletions, reverse=True):
        del data[d:d + 17]
    data = bytes(data)
    frames = list(parse_stream([data[i:i + size] for i in range(0, len(data), size)]))
    assert len(frames) <= 4 + len(deletions) + len(flips)
    for f in frames:
        assert f.points.dtype == np.float32 and f.points.shape[1] == 4
        if f.snr is not None:
            assert len(f.snr) == len(f.points)


def test_bounded_memory_on_a_long_garbage_stream():
    """50 MB of magic-riddled noise: the parser's buffer stays bounded (no packet is accumulated)."""
    rng = np.random.default_rng(3)
    block = bytearray(rng.integers(0, 256, 1 << 16, dtype=np.uint8).tobytes())
    for pos in range(0, len(block) - 48, 997):  # magic words with plausible headers everywhere
        block[pos:pos + 8] = MAGIC_BYTES
        block[pos + 12:pos + 16] = struct.pack("<I", 100_000)
    block = bytes(block)
    tracemalloc.start()
    n = sum(1 for _ in parse_stream(block for _ in range(800)))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert n == 0
    assert peak < 2_000_000, peak


# --- the .cfg -------------------------------------------------------------------------------

CFG = """% a typical IWR1443 demo profile
sensorStop
flushCfg
dfeDataOutputMode 1
channelCfg 15 7 0
profileCfg 0 77 7 7 58 0 0 68 1 256 5500 0 0 30
chirpCfg 0 0 0 0 0 0 0 1
chirpCfg 1 1 0 0 0 0 0 4
chirpCfg 2 2 0 0 0 0 0 2
frameCfg 0 2 32 0 100 1 0
sensorStart
"""


def test_parse_cfg_derives_frame_period_and_doppler_resolution():
    cfg = parse_cfg(CFG)
    assert cfg.frame_period_s == pytest.approx(0.1)
    assert cfg.num_doppler_bins == 32 and cfg.chirps_per_loop == 3
    # lambda / (2 N T_loop) with lambda = c / 77 GHz, T_loop = 3 x (7 + 58) us
    expected = (299_792_458.0 / 77e9) / (2 * 32 * 3 * 65e-6)
    assert cfg.doppler_resolution_mps == pytest.approx(expected, rel=1e-9)
    assert 0.2 < cfg.doppler_resolution_mps < 0.4  # mHomeGes' Doppler step is ~0.356 m/s
    assert config_lines(CFG)[0] == "sensorStop" and len(config_lines(CFG)) == 10


@pytest.mark.parametrize("text, word", [("frameCfg 0 2 32 0 100 1 0", "profileCfg"),
                                        ("profileCfg 0 77 7 7 58 0 0 68 1 256 5500 0 0 30", "frameCfg"),
                                        ("profileCfg 0 x 7\nframeCfg 0 2 32 0 100 1 0", "profileCfg")])
def test_parse_cfg_errors_name_the_line(text, word):
    with pytest.raises(ValueError, match=word):
        parse_cfg(text)


class FakeBoard:
    """The demo's CLI: echoes each command, then Done (or Error for unknown commands)."""

    def __init__(self, fail_on: str | None = None, silent: bool = False):
        self.written: list[str] = []
        self.pending: list[bytes] = []
        self.fail_on, self.silent = fail_on, silent

    def write(self, data: bytes) -> None:
        line = data.decode().strip()
        self.written.append(line)
        if self.silent:
            return
        self.pending.append(data)
        if line.startswith("sensorStop"):
            self.pending.append(b"Ignored: Sensor is already stopped\n")
        self.pending.append(b"Error -1\n" if self.fail_on and line.startswith(self.fail_on) else b"Done\n")

    def readline(self) -> bytes:
        return self.pending.pop(0) if self.pending else b""


def test_send_config_waits_for_done_per_line():
    board = FakeBoard()
    send_config(board, config_lines(CFG))
    assert board.written == config_lines(CFG)
    assert not board.pending  # every reply consumed by its own command


def test_send_config_raises_naming_the_rejected_command():
    with pytest.raises(TIError, match="channelCfg"):
        send_config(FakeBoard(fail_on="channelCfg"), config_lines(CFG))


def test_send_config_times_out_on_a_silent_board():
    t = iter(range(1000))
    with pytest.raises(TIError, match="did not answer"):
        send_config(FakeBoard(silent=True), ["sensorStop"], timeout_s=2.0, clock=lambda: next(t))
