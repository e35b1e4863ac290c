"""Frame sources: replay, mhomeges, tlv and ti (a fake board), sim (once the script module exists)."""

from __future__ import annotations

import gzip
import time

import numpy as np
import pytest

from waveman.io.dataset import Sample, write_dataset
from waveman.io.sources import FrameSource, default_data_port, open_source
from waveman.io.ti import build_packet
from waveman.radar.pointcloud import PointCloud

CFG = """sensorStop
profileCfg 0 77 7 7 58 0 0 68 1 256 5500 0 0 30
chirpCfg 0 0 0 0 0 0 0 1
chirpCfg 1 1 0 0 0 0 0 4
frameCfg 0 1 16 0 100 1 0
sensorStart
"""


def cloud(n, rng, t=0.0):
    return PointCloud.from_xyz(rng.normal(0, .2, n), 2 + rng.normal(0, .1, n), rng.normal(0, .2, n),
                               rng.normal(0, 1, n), np.ones(n), timestamp=t)


@pytest.fixture
def dataset(tmp_path):
    rng = np.random.default_rng(0)
    samples = [Sample([cloud(8, rng) for _ in range(n)],
                      {"gesture": g, "label": lab, "position": p, "kind": k})
               for n, g, lab, p, k in [(20, "wave", "wave", "P1", "gesture"), (15, "walk", "none", "P3", "reject"),
                                       (25, "push", "push", "P2", "gesture")]]
    return write_dataset(tmp_path / "d.h5", samples, radar_config={"frame_period_s": 0.05})


def test_replay_separates_samples_with_quiet_frames(dataset):
    with open_source(f"replay:{dataset}", realtime=False) as src:
        assert src.frame_period_s == 0.05
        pairs = list(src.frames_with_truth())
    gap = 30  # 1.5 s at 20 frames/s
    assert len(pairs) == gap + 20 + gap + 15 + gap + 25 + gap
    t = np.array([f.timestamp for f, _ in pairs])
    np.testing.assert_allclose(np.diff(t), 0.05)
    active = [tr["event"] for _, tr in pairs if tr["active"]]
    assert active == [0] * 20 + [1] * 15 + [2] * 25
    gestures = {tr["event"]: (tr["gesture"], tr["motion"]) for _, tr in pairs if tr["active"]}
    assert gestures == {0: ("wave", None), 1: (None, "walk"), 2: ("push", None)}
    assert all(len(f) == 0 for f, tr in pairs if not tr["active"])
    assert all(len(f) == 8 for f, tr in pairs if tr["active"])


def test_realtime_pacing(dataset):
    src = open_source(f"replay:{dataset}", realtime=True)
    start = time.monotonic()
    for k, _ in enumerate(src):
        if k == 12:
            break
    elapsed = time.monotonic() - start
    assert 0.55 <= elapsed < 1.5  # 12 periods of 50 ms (upper bound loose: a busy machine)
    start = time.monotonic()
    assert sum(1 for _ in open_source(f"replay:{dataset}", realtime=False)) == 180
    assert time.monotonic() - start < 2.0


def test_mhomeges_restores_missing_frames_as_empty(tmp_path):
    rows = ["Frame #,# Obj,X,Y,Z,Doppler,Intensity"]
    present = list(range(100, 108)) + list(range(130, 137))   # two repetitions, a 22-frame pause
    for fi in present:
        for k in range(3):
            rows.append(f"{fi},3,{0.1 * k:.2f},1.50,0.10,0.356,{200 + k}")
    path = tmp_path / "point_801_1.5m_push.csv.gz"
    with gzip.open(path, "wt") as fh:
        fh.write("\n".join(rows) + "\n")
    with open_source(f"mhomeges:{path}", realtime=False) as src:
        assert src.frame_period_s == pytest.approx(0.1)
        assert src.radar_config.name == "iwr1443"
        pairs = list(src.frames_with_truth())
    assert len(pairs) == 137 - 100
    assert [len(f) for f, _ in pairs[:9]] == [3] * 8 + [0]
    np.testing.assert_allclose(np.diff([f.timestamp for f, _ in pairs]), 0.1, atol=1e-9)
    events = [tr["event"] for _, tr in pairs]
    assert events[:8] == [0] * 8 and events[-7:] == [1] * 7 and set(events[8:30]) == {None}
    assert pairs[0][1]["gesture"] == "push"


def capture(tmp_path, sdk=3, garbage=b""):
    rng = np.random.default_rng(2)
    packets = []
    for k in range(10):
        pts = np.c_[rng.normal(0, .3, (6, 1)), 2 + rng.normal(0, .1, (6, 1)), rng.normal(0, .2, (6, 2))]
        if sdk >= 3:
            packets.append(build_packet(50 + k, pts, snr_db=np.full(6, 15.0), noise_db=np.full(6, 30.0)))
        else:
            packets.append(build_packet(50 + k, pts, sdk=2, platform=0xA1443, doppler_idx=[1, 2, 3, 13, 14, 15]))
    path = tmp_path / "capture.bin"
    path.write_bytes(garbage.join(packets[:5]) + packets[5][:30] + b"".join(packets[6:]))  # packet 55 truncated
    return path


def test_tlv_capture_sdk3(tmp_path):
    path = capture(tmp_path, garbage=b"\xaa" * 13)
    with open_source(f"tlv:{path}", realtime=False) as src:
        frames = list(src)
    assert [f.frame_index for f in frames] == [50, 51, 52, 53, 54, 56, 57, 58, 59]
    # timestamps follow the frame counter, so the lost packet keeps its time slot
    np.testing.assert_allclose([f.timestamp for f in frames], [0, .05, .1, .15, .2, .3, .35, .4, .45], atol=1e-9)
    assert np.allclose(frames[0].snr, 15.0)


def test_tlv_capture_sdk2_needs_cfg(tmp_path):
    path = capture(tmp_path, sdk=2)
    with pytest.raises(ValueError, match="--cfg"):
        list(open_source(f"tlv:{path}", realtime=False))
    cfg = tmp_path / "radar.cfg"
    cfg.write_text(CFG)
    with open_source(f"tlv:{path}", realtime=False, ti_cfg=cfg) as src:
        assert src.frame_period_s == pytest.approx(0.1)
        frames = list(src)
    dv = (299_792_458.0 / 77e9) / (2 * 16 * 2 * 65e-6)
    np.testing.assert_allclose(frames[0].velocity, np.array([1, 2, 3, -3, -2, -1]) * dv, rtol=1e-5)
    assert frames[1].timestamp == pytest.approx(0.1)


def test_ti_source_sends_cfg_and_parses_data_port(tmp_path, monkeypatch):
    import serial

    cfg = tmp_path / "radar.cfg"
    cfg.write_text(CFG)
    data = capture(tmp_path).read_bytes()
    opened = {}

    class FakeSerial:
        def __init__(self, port, baud, timeout=None):
            opened[port] = self
            self.port, self.baud, self.written, self.replies = port, baud, [], []
            self.stream = [data[i:i + 100] for i in range(0, len(data), 100)]
            self.is_open = True

        def write(self, b):
            self.written.append(b.decode().strip())
            self.replies.append(b"Done\n")

        def readline(self):
            return self.replies.pop(0) if self.replies else b""

        @property
        def in_waiting(self):
            return 100

        def read(self, n):
            return self.stream.pop(0) if self.stream else b""

        def reset_input_buffer(self):
            pass

        def close(self):
            self.is_open = False

    monkeypatch.setattr(serial, "Serial", FakeSerial)
    src = open_source("ti:/dev/ttyUSB0", ti_cfg=cfg)
    assert set(opened) == {"/dev/ttyUSB0", "/dev/ttyUSB1"}
    assert opened["/dev/ttyUSB0"].baud == 115200 and opened["/dev/ttyUSB1"].baud == 921600
    assert opened["/dev/ttyUSB0"].written[0] == "sensorStop" and "frameCfg 0 1 16 0 100 1 0" in opened["/dev/ttyUSB0"].written
    before = time.time()
    frames = []
    for f in src:
        frames.append(f)
        if len(frames) == 9:
            break
    src.close()
    assert [f.frame_index for f in frames] == [50, 51, 52, 53, 54, 56, 57, 58, 59]
    assert all(before <= f.timestamp <= time.time() for f in frames)  # stamped on arrival
    assert opened["/dev/ttyUSB0"].written[-1] == "sensorStop" and not opened["/dev/ttyUSB1"].is_open


def test_ti_source_needs_cfg():
    with pytest.raises(ValueError, match="--cfg"):
        open_source("ti:/dev/ttyUSB0")


def test_default_data_port():
    assert default_data_port("/dev/ttyUSB0") == "/dev/ttyUSB1"
    assert default_data_port("/dev/ttyACM8") == "/dev/ttyACM9"
    assert default_data_port("COM3") == "COM4"


@pytest.mark.parametrize("spec, err, word", [("nope:file", ValueError, "SCHEME"), ("replay", ValueError, "SCHEME"),
                                             ("replay:/no/such.h5", FileNotFoundError, "no such"),
                                             ("tlv:", ValueError, "needs a path"),
                                             ("mhomeges:/no/such.csv.gz", FileNotFoundError, "no such")])
def test_bad_specs(spec, err, word):
    with pytest.raises(err, match=word):
        open_source(spec)


def test_sim_source(tmp_path):
    script = tmp_path / "room.toml"
    script.write_text("""seed = 3
[radar]
preset = "mercury60"
height_m = 1.3
[[events]]
at_s = 0.5
position = "P1"
gesture = "wave"
[[events]]
at_s = 4.0
distance_m = 3.0
azimuth_deg = 20.0
motion = "walk"
""")
    with open_source(f"sim:{script}", realtime=False) as src:
        assert isinstance(src, FrameSource) and src.frame_period_s == pytest.approx(0.05)
        assert src.radar_config.name == "mercury60" and src.radar_config.frame_period_s == src.frame_period_s
        pairs = list(src.frames_with_truth())
    t = np.array([f.timestamp for f, _ in pairs])
    np.testing.assert_allclose(np.diff(t), 0.05, atol=1e-9)
    assert {tr["gesture"] for _, tr in pairs if tr["active"]} >= {"wave"}
    assert {tr["motion"] for _, tr in pairs if tr["active"]} >= {"walk"}
    assert any(len(f) for f, tr in pairs if tr["active"])


# --- tlv: files that are not captures -------------------------------------------------------

def test_tlv_refuses_a_dataset_file(dataset):
    with pytest.raises(ValueError, match="not a TLV capture of a TI data port but an HDF5 file.*replay:"):
        open_source(f"tlv:{dataset}", realtime=False)


def test_tlv_refuses_bytes_without_the_magic_word(tmp_path):
    path = tmp_path / "noise.bin"
    path.write_bytes(np.random.default_rng(1).integers(0, 256, 50_000, dtype=np.uint8).tobytes())
    with pytest.raises(ValueError, match="no TI magic word .* in its first 50000 bytes"):
        open_source(f"tlv:{path}", realtime=False)


def test_tlv_with_magic_words_but_no_valid_frame_fails_at_the_end(tmp_path):
    from waveman.io.ti import MAGIC

    path = tmp_path / "broken.bin"
    path.write_bytes((MAGIC + b"\xff" * 40) * 20)  # headers with impossible lengths
    with open_source(f"tlv:{path}", realtime=False) as src:
        with pytest.raises(ValueError, match="no valid frame in the capture"):
            list(src)


def test_tlv_folder_is_refused(tmp_path):
    with pytest.raises(ValueError, match="is a folder"):
        open_source(f"tlv:{tmp_path}", realtime=False)
