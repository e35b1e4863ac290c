"""A live TI mmWave board: its two serial ports, its configuration, and a link that survives unplugging.

:class:`TIBoard` opens the command and data ports, sends the checked .cfg (unless the board is
used as it is already configured) and yields the data port's bytes. When a port is lost (the
USB cable pulled, the board reset), it reopens both with exponential back-off, and once they are
back it waits for the board's frames; a board that sends none within ``probe_s`` has lost its
configuration (a USB-powered board rebooted) and is configured again. The stream goes on.

:class:`LinkState` is what a user interface shows: ``up``/``down``, frames received, frames
lost (gaps in the board's frame counter), counter restarts and reconnects. Listeners hear each
change of state, from the thread reading the board.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, Iterator, Sequence

from .ti import TIError, send_config

#: First wait before reopening a lost port, and the longest one (seconds; the wait doubles).
BACKOFF_MIN_S = 0.25
BACKOFF_MAX_S = 5.0
#: A reopened board that sends nothing for this long (at least 10 frame periods) is configured again.
PROBE_S = 1.0
#: Read timeout of the data port: how often the reader looks at ``close()``.
DATA_TIMEOUT_S = 0.1


class LinkState:
    """The state of a live board's link, safe to read from any thread.

    ``state`` is ``connecting`` until the first frame, ``up`` while frames arrive, ``down``
    from a lost port until the next frame. ``lost_frames`` counts the gaps of the board's frame
    counter; a counter that goes back (the board restarted) is counted in ``counter_restarts``.
    """

    def __init__(self, port: str, clock: Callable[[], float] = time.monotonic):
        self.port = port
        self.state = "connecting"
        self.frames = 0
        self.lost_frames = 0
        self.counter_restarts = 0
        self.reconnects = 0
        self.reconfigurations = 0
        self.detail = ""
        self.clock = clock
        self.changed_at = clock()
        self.last_frame_number: int | None = None
        self._listeners: list[Callable[[LinkState], None]] = []
        self._lock = threading.Lock()

    @property
    def error(self) -> str | None:
        """Why the link is down (None while it is not)."""
        return self.detail if self.state == "down" else None

    def subscribe(self, listener: Callable[["LinkState"], None]) -> None:
        """Call ``listener(link)`` after each change of ``state`` (from the reading thread)."""
        self._listeners.append(listener)

    def _set(self, state: str, detail: str) -> None:
        with self._lock:
            if state == self.state:
                return
            self.state, self.detail, self.changed_at = state, detail, self.clock()
        for listener in list(self._listeners):
            listener(self)

    def down(self, detail: str) -> None:
        self._set("down", detail)

    def frame(self, frame_number: int) -> None:
        """Count one received frame; a jump of the counter counts the frames lost in between."""
        with self._lock:
            last = self.last_frame_number
            if last is not None:
                if frame_number > last:
                    self.lost_frames += frame_number - last - 1
                else:
                    self.counter_restarts += 1
            self.last_frame_number = frame_number
            self.frames += 1
        if self.state != "up":
            self._set("up", "frames arriving")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able snapshot (``state``, ``port``, counters, ``detail``, ``for_s`` in that state)."""
        with self._lock:
            return {"state": self.state, "port": self.port, "frames": self.frames, "lost_frames": self.lost_frames,
                    "counter_restarts": self.counter_restarts, "reconnects": self.reconnects,
                    "reconfigurations": self.reconfigurations, "detail": self.detail,
                    "for_s": round(self.clock() - self.changed_at, 3)}

    @property
    def notable(self) -> bool:
        """Worth a line to the user: the link is down, or back up after a reconnect (not the first frame)."""
        return self.state == "down" or (self.state == "up" and self.reconnects > 0)

    def describe(self) -> str:
        """One line for a terminal: ``radar link down (PORT: why); reconnecting`` or ``radar link up ...``."""
        if self.state == "down":
            return f"radar link down ({self.port}: {self.detail}); reconnecting"
        return (f"radar link {self.state} on {self.port} ({self.frames} frames, {self.lost_frames} lost, "
                f"{self.reconnects} reconnects)")


class TIBoard:
    """Command and data ports of one board running the SDK demo.

    Parameters
    ----------
    cmd_port, data_port : serial port names (``/dev/ttyUSB0``, ``COM3``, a udev symlink).
    lines : the .cfg lines to send (``(number, line)`` pairs from :func:`waveman.io.ti.read_cfg`).
    configure : False uses a board that is already configured and streaming: nothing is sent,
        the command port is not opened, and the board is left running on close.
    source : the .cfg's name in messages.
    frame_period_s : the radar's frame period (sets how long a reopened board may stay silent).
    open_port : ``open_port(name, baud, timeout_s)`` -> an open port (default: ``serial.Serial``).
    """

    def __init__(self, cmd_port: str, data_port: str, lines: Sequence = (), *, configure: bool = True,
                 source: str = "cfg", frame_period_s: float = 0.05, cmd_baud: int = 115200,
                 data_baud: int = 921600, answer_timeout_s: float = 2.0, backoff_min_s: float = BACKOFF_MIN_S,
                 backoff_max_s: float = BACKOFF_MAX_S, probe_s: float = PROBE_S,
                 open_port: Callable[[str, int, float], Any] | None = None):
        self.cmd_port, self.data_port = cmd_port, data_port
        self.lines = list(lines)
        self.configure = configure
        self.source = source
        self.cmd_baud, self.data_baud = cmd_baud, data_baud
        self.answer_timeout_s = answer_timeout_s
        self.backoff_min_s, self.backoff_max_s = backoff_min_s, backoff_max_s
        self.probe_s = max(probe_s, 10 * frame_period_s)
        self._open_port = open_port or _serial_port
        self.link = LinkState(data_port)
        self._cmd = self._data = None
        self._closed = threading.Event()
        self._in_read = False
        self._lock = threading.Lock()

    # -- opening -------------------------------------------------------------------------------
    def _open_ports(self) -> None:
        cmd = self._open_port(self.cmd_port, self.cmd_baud, 0.5) if self.configure else None
        try:
            data = self._open_port(self.data_port, self.data_baud, DATA_TIMEOUT_S)
        except BaseException:
            _close_quietly(cmd)
            raise
        with self._lock:
            self._cmd, self._data = cmd, data

    def _send_config(self) -> None:
        self._data.reset_input_buffer()
        send_config(self._cmd, self.lines, timeout_s=self.answer_timeout_s, source=self.source)

    def open(self) -> "TIBoard":
        """Open the ports and configure the board; ValueError (one line) when that fails."""
        try:
            self._open_ports()
        except OSError as exc:  # serial.SerialException is an OSError
            raise ValueError(f"cannot open the serial ports {self.cmd_port}, {self.data_port} ({exc})") from None
        if self.configure:
            try:
                self._send_config()
            except BaseException:
                self._close_ports()
                raise
        return self

    # -- reading -------------------------------------------------------------------------------
    def chunks(self) -> Iterator[bytes]:
        """The data port's bytes until :meth:`close`, across lost ports (reopened with back-off)."""
        probe_until = None   # after a reconnect: when a silent board is configured again
        while not self._closed.is_set():
            data = self._data
            try:
                if data is None:
                    if not self._reconnect():
                        return
                    probe_until = time.monotonic() + self.probe_s if self.configure else None
                    continue
                with self._lock:
                    if self._closed.is_set():
                        break
                    self._in_read = True
                try:
                    chunk = data.read(max(1, data.in_waiting))
                finally:
                    with self._lock:
                        self._in_read = False
                if self._closed.is_set():
                    break
                if not chunk and probe_until is not None and time.monotonic() > probe_until:
                    probe_until = None
                    self.link.reconfigurations += 1
                    self._send_config()
            except (OSError, TIError) as exc:  # a lost port (SerialException is an OSError), a mute board
                if self._closed.is_set():
                    return
                self.link.down(str(exc) or type(exc).__name__)
                self._close_ports()
                continue
            if chunk:
                probe_until = None
                yield chunk
        self._close_ports()  # close() leaves the ports to a reader inside read()

    def _reconnect(self) -> bool:
        """Reopen both ports, waiting longer after each failure; False once closed."""
        delay = self.backoff_min_s
        while not self._closed.wait(delay):
            try:
                self._open_ports()
            except OSError as exc:
                self.link.detail = str(exc) or type(exc).__name__
                delay = min(2 * delay, self.backoff_max_s)
                continue
            self.link.reconnects += 1
            return True
        return False

    # -- closing -------------------------------------------------------------------------------
    def _close_ports(self) -> None:
        with self._lock:
            cmd, data, self._cmd, self._data = self._cmd, self._data, None, None
        _close_quietly(cmd)
        _close_quietly(data)

    def close(self) -> None:
        """Stop the sensor (when this board was configured here) and close the ports."""
        if self._closed.is_set():
            return
        with self._lock:
            self._closed.set()
            reading = self._in_read
        cmd = self._cmd
        if cmd is not None and self.configure:
            try:
                cmd.write(b"sensorStop\n")
            except OSError:
                pass
        if not reading:  # else the reader closes them when its read returns (within DATA_TIMEOUT_S)
            self._close_ports()


def _serial_port(name: str, baud: int, timeout_s: float):
    import serial

    return serial.Serial(name, baud, timeout=timeout_s)


def _close_quietly(port) -> None:
    if port is not None:
        try:
            port.close()
        except OSError:
            pass
