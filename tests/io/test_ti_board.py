"""A live TI board, faked on two pseudo-terminals: configuration errors, unplugging, --no-config.

The fake board answers like the SDK demo's CLI (echo, ``Done`` or ``Error -1``, the prompt
``mmwDemo:/>``), streams SDK 3 TLV packets on its data port once started, and can be unplugged
(both pseudo-terminals closed, as when the USB cable is pulled) and plugged back. Its ports are
reached through stable symlinks, as udev's ``/dev/serial/by-id`` names are.
"""

from __future__ import annotations

import os
import threading
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from waveman import cli
from waveman.cli import main
from waveman.io.sources import open_source
from waveman.io.ti import PROMPT, TIConfigRejected, build_packet

pytest.importorskip("serial")

CFG = """% IWR6843, 20 frames/s
sensorStop
flushCfg
dfeDataOutputMode 1
channelCfg 15 7 0
profileCfg 0 60 7 6 57 0 0 70 1 256 5500 0 0 30
chirpCfg 0 0 0 0 0 0 0 1
chirpCfg 1 1 0 0 0 0 0 4
frameCfg 0 1 16 0 50 1 0
sensorStart
"""
POINTS = np.array([[0.1, 1.5, 0.2, 0.3], [-0.2, 2.0, 0.0, -0.5]], np.float32)


class FakeBoard:
    """The SDK demo on two pseudo-terminals; ``unplug()`` / ``plug()`` pull and reconnect the cable.

    ``usb_powered``: plugging back is a reboot (not configured, frame counter from 1); otherwise
    the board keeps running while unplugged and its frame counter goes on.
    """

    def __init__(self, folder: Path, *, streaming: bool = False, reject: str | None = None,
                 usb_powered: bool = False, period_s: float = 0.02):
        self.cmd_path, self.data_path = folder / "ttyCMD", folder / "ttyDATA"
        self.reject, self.usb_powered, self.period_s = reject, usb_powered, period_s
        self.streaming = streaming
        self.frame_number = 0
        self.received: list[str] = []
        self.sent_frames: list[int] = []        # frame numbers written to a plugged data port
        self.unplugged_frames: list[int] = []   # frame numbers made while the cable was out
        self._fds: list[int] = []
        self._cmd_buf = b""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.plug()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def plug(self) -> None:
        with self._lock:
            if self.usb_powered:  # power came back with the cable: a fresh, unconfigured board
                self.streaming, self.frame_number = False, 0
            fds = []
            for link in (self.cmd_path, self.data_path):
                master, slave = os.openpty()
                tty.setraw(slave)
                os.set_blocking(master, False)
                link.unlink(missing_ok=True)
                link.symlink_to(os.ttyname(slave))
                fds += [master, slave]
            self._fds = fds
            self._cmd_buf = b""

    def unplug(self) -> None:
        with self._lock:
            for fd in self._fds:
                os.close(fd)
            self._fds = []
            self.cmd_path.unlink(missing_ok=True)
            self.data_path.unlink(missing_ok=True)

    @property
    def plugged(self) -> bool:
        return bool(self._fds)

    def _write(self, fd: int, data: bytes) -> bool:
        try:
            os.write(fd, data)
            return True
        except (BlockingIOError, OSError):  # nobody reads: a UART drops the bytes
            return False

    def _answer(self, line: str) -> None:
        cmd = self._fds[0]
        self.received.append(line)
        out = line.encode() + b"\r\n"  # the demo echoes what it read
        word = line.split()[0]
        if self.reject and word == self.reject:
            out += b"Error -1\r\n"
        else:
            if word == "sensorStop":
                if not self.streaming:
                    out += b"Ignored: Sensor is already stopped\r\n"
                self.streaming = False
            elif word == "sensorStart":
                self.streaming, self.frame_number = True, 0
            out += b"Done\r\n"
        self._write(cmd, out + b"\r\n" + PROMPT.encode())

    def _run(self) -> None:
        next_frame = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                if self.plugged:
                    try:
                        self._cmd_buf += os.read(self._fds[0], 4096)
                    except (BlockingIOError, OSError):
                        pass
                    while b"\n" in self._cmd_buf:
                        raw, self._cmd_buf = self._cmd_buf.split(b"\n", 1)
                        if raw.strip():
                            self._answer(raw.decode().strip())
                now = time.monotonic()
                if self.streaming and now >= next_frame:
                    next_frame = now + self.period_s
                    self.frame_number += 1
                    if not self.plugged:
                        self.unplugged_frames.append(self.frame_number)
                    elif self._write(self._fds[2], build_packet(self.frame_number, POINTS)):
                        self.sent_frames.append(self.frame_number)
            time.sleep(0.002)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        if self.plugged:
            self.unplug()

    @property
    def spec(self) -> str:
        return f"ti:{self.cmd_path},{self.data_path}"


@pytest.fixture
def cfg(tmp_path):
    path = tmp_path / "radar.cfg"
    path.write_text(CFG)
    return path


@pytest.fixture
def board_factory(tmp_path):
    boards = []

    def make(**kw):
        boards.append(FakeBoard(tmp_path, **kw))
        return boards[-1]

    yield make
    for b in boards:
        b.close()


class Collector:
    """Iterates a source on a thread; records frame numbers and the link's state changes."""

    def __init__(self, src):
        self.src, self.frames, self.events = src, [], []
        src.link.subscribe(lambda link: self.events.append(link.state))
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        for f in self.src:
            self.frames.append(f.frame_index)

    def wait(self, condition, timeout_s: float = 5.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if condition():
                return True
            time.sleep(0.01)
        return False

    def stop(self):
        self.src.close()
        self._thread.join(3)
        assert not self._thread.is_alive()


def test_configures_the_board_and_streams(board_factory, cfg):
    board = board_factory()
    src = open_source(board.spec, ti_cfg=cfg)
    run = Collector(src)
    assert run.wait(lambda: len(run.frames) >= 10)
    run.stop()
    expected = [line.split("%")[0].strip() for line in CFG.splitlines() if line.split("%")[0].strip()]
    assert board.received == expected + ["sensorStop"]  # the .cfg once, then stopped on close
    assert run.frames[:10] == list(range(1, 11))
    assert src.link.lost_frames == 0 and src.link.state == "up"


def test_rejected_line_names_its_number_and_the_answer(board_factory, cfg):
    board = board_factory(reject="profileCfg")
    with pytest.raises(TIConfigRejected) as info:
        open_source(board.spec, ti_cfg=cfg)
    err = info.value
    assert isinstance(err, ValueError)
    assert (err.line_number, err.reply) == (6, "Error -1")
    line = "profileCfg 0 60 7 6 57 0 0 70 1 256 5500 0 0 30"
    assert str(err) == f"{cfg} line 6: the board answered 'Error -1' to '{line}'"
    assert board.received[-1].startswith("profileCfg")  # nothing after the rejected line


def test_rejected_line_is_one_cli_line_with_exit_2(board_factory, cfg, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cli, "STAGES", (cli.dashboard_cli,))  # only the stage under test
    board = board_factory(reject="frameCfg")
    code = main(["collect", "--source", board.spec, "--cfg", str(cfg), "--out", str(tmp_path / "o.h5"), "--yes"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err == [f"waveman collect: error: {cfg} line 9: the board answered 'Error -1' to 'frameCfg 0 1 16 0 50 1 0'"]
    assert not (tmp_path / "o.h5").exists()


@pytest.mark.parametrize("bad, words", [
    ("advFrameCfg 2 0 0 1 0", ["line 10", "advFrameCfg is not supported"]),
    ("frameCfg 0 1 300 0 50 1 0", ["line 10", "numLoops 300", "1..255"]),
    ("profileCfg 0 70 7 6 57 0 0 70 1 256 5500 0 0 30", ["line 10", "startFreq 70 GHz", "60-64 GHz, 76-81 GHz"]),
    ("profileCfg 0 63 7 6 57 0 0 70 1 256 5500 0 0 30", ["line 10", "ramp ends at 66.990 GHz"]),
])
def test_unsupported_or_out_of_range_lines_are_refused_before_anything_is_sent(board_factory, tmp_path, bad, words):
    board = board_factory()
    path = tmp_path / "bad.cfg"
    path.write_text(CFG.replace("sensorStart\n", f"{bad}\nsensorStart\n"))
    with pytest.raises(ValueError) as info:
        open_source(board.spec, ti_cfg=path)
    assert all(w in str(info.value) for w in words), str(info.value)
    time.sleep(0.05)
    assert board.received == []


def test_unplug_and_reconnect_resumes_and_counts_the_lost_frames(board_factory, cfg):
    board = board_factory()
    src = open_source(board.spec, ti_cfg=cfg)
    run = Collector(src)
    assert run.wait(lambda: len(run.frames) >= 10)
    board.unplug()
    assert run.wait(lambda: src.link.state == "down", 2.0)
    assert src.link.error  # why: the port's error
    time.sleep(0.3)
    board.plug()
    n = len(run.frames)
    assert run.wait(lambda: len(run.frames) >= n + 10, 6.0), src.link.to_dict()
    run.stop()
    frames = run.frames
    assert run.events == ["up", "down", "up"]
    assert src.link.notable and "1 reconnects" in src.link.describe()
    assert src.link.reconnects == 1 and src.link.counter_restarts == 0
    # the board kept running, so it was not configured again and its counter went on
    assert board.received.count("sensorStart") == 1 and src.link.reconfigurations == 0
    gaps = sum(b - a - 1 for a, b in zip(frames, frames[1:]))
    assert src.link.lost_frames == gaps
    # every frame made while the cable was out is lost, and at least 0.3 s of them (20 ms period)
    assert set(board.unplugged_frames) <= set(range(frames[0], frames[-1] + 1)) - set(frames)
    assert len(board.unplugged_frames) >= 10 and src.link.lost_frames >= len(board.unplugged_frames)
    assert set(frames) <= set(board.sent_frames)


def test_a_rebooted_usb_powered_board_is_configured_again(board_factory, cfg):
    board = board_factory(usb_powered=True)
    src = open_source(board.spec, ti_cfg=cfg)
    run = Collector(src)
    assert run.wait(lambda: len(run.frames) >= 5)
    board.unplug()
    assert run.wait(lambda: src.link.state == "down", 2.0)
    board.plug()
    n = len(run.frames)
    assert run.wait(lambda: len(run.frames) >= n + 5, 8.0), src.link.to_dict()
    run.stop()
    assert board.received.count("sensorStart") == 2 and src.link.reconfigurations == 1
    assert src.link.counter_restarts == 1  # the counter started again at 1
    assert run.frames[n:n + 3] == [1, 2, 3]


def test_no_config_uses_an_already_configured_board_as_it_is(board_factory):
    board = board_factory(streaming=True)
    src = open_source(board.spec, configure=False)
    run = Collector(src)
    assert run.wait(lambda: len(run.frames) >= 10)
    run.stop()
    time.sleep(0.05)
    assert board.received == []        # not a byte sent, not even sensorStop on close
    assert board.streaming
    assert all(b == a + 1 for a, b in zip(run.frames, run.frames[1:]))


def test_ti_without_cfg_says_cfg_or_no_config():
    with pytest.raises(ValueError, match="--cfg radar.cfg.*--no-config"):
        open_source("ti:/dev/ttyUSB0")


def test_missing_port_is_one_line(tmp_path, cfg):
    with pytest.raises(ValueError, match="cannot open the serial ports"):
        open_source(f"ti:{tmp_path}/nothing0,{tmp_path}/nothing1", ti_cfg=cfg)
