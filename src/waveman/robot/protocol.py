"""The WaveMan wire protocol: one signed JSON object per UDP datagram (docs/protocol.md).

::

    {"v": 1, "type": "gesture", "seq": 17, "t": 1765630000.123, "gesture": "wave",
     "confidence": 0.97, "user": {"range_m": 2.1, "azimuth_deg": -12.0, ...}, "sig": "<hex>"}
    {"v": 1, "type": "heartbeat", "seq": 18, "t": 1765630001.0, "sig": "<hex>"}

``sig`` is the hex HMAC-SHA256, under the shared key, of the canonical JSON of the message
without ``sig``: ``json.dumps(m, sort_keys=True, separators=(",", ":"), ensure_ascii=False)``
in UTF-8. The receiver re-serialises what it parsed, so the signature covers the values, not
the sender's spacing. Pure standard library: this runs on the robot's own computer.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Tuple

#: Gesture names the protocol carries: the five gestures of ``waveman.labels`` (a test keeps them
#: equal), repeated here so that the bridge needs nothing outside this package.
GESTURES: Tuple[str, ...] = ("wave", "beckon", "push", "swipe_left", "swipe_right")

VERSION = 1
MAX_DATAGRAM_BYTES = 4096
#: Accepted difference between a datagram's ``t`` and the receiver's clock.
TIME_WINDOW_S = 2.0
TYPES = ("gesture", "heartbeat")
KEY_ENV = "WAVEMAN_KEY"

_REQUIRED = {"gesture": {"v", "type", "seq", "t", "gesture", "confidence"}, "heartbeat": {"v", "type", "seq", "t"}}
_OPTIONAL = {"gesture": {"user", "sig"}, "heartbeat": {"sig"}}
_USER_FIELDS = ("range_m", "azimuth_deg", "elevation_deg", "x", "y", "z")


class Rejected(ValueError):
    """A datagram the receiver refuses; ``reason`` is a short machine-readable word."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


# --- keys and signatures -------------------------------------------------------------------

def load_key(key_file: str | Path | None = None, env: dict | None = None) -> bytes | None:
    """The shared key: the text of ``key_file`` (surrounding whitespace stripped) or ``$WAVEMAN_KEY``,
    as UTF-8 bytes; None when neither is given. An empty key is an error, never "unsigned"."""
    env = os.environ if env is None else env
    if key_file is not None:
        p = Path(key_file)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise FileNotFoundError(f"--key-file {p}: no such file") from None
        except UnicodeDecodeError:
            raise ValueError(f"--key-file {p}: not UTF-8 text") from None
        source = f"--key-file {p}"
    elif env.get(KEY_ENV) is not None:
        text, source = env[KEY_ENV], f"${KEY_ENV}"
    else:
        return None
    key = text.strip().encode("utf-8")
    if not key:
        raise ValueError(f"{source}: the key is empty")
    return key


def canonical(message: dict[str, Any]) -> bytes:
    """The signed bytes: canonical JSON of ``message`` without ``sig``."""
    body = {k: v for k, v in message.items() if k != "sig"}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False).encode("utf-8")


def signature(message: dict[str, Any], key: bytes) -> str:
    return hmac.new(key, canonical(message), hashlib.sha256).hexdigest()


def sign(message: dict[str, Any], key: bytes) -> dict[str, Any]:
    """A copy of ``message`` with its ``sig``."""
    out = {k: v for k, v in message.items() if k != "sig"}
    out["sig"] = signature(out, key)
    return out


def verify(message: dict[str, Any], key: bytes) -> bool:
    """Whether ``message['sig']`` is the right signature (constant-time comparison)."""
    sig = message.get("sig")
    if not isinstance(sig, str):
        return False
    return hmac.compare_digest(sig.encode("ascii", errors="replace"), signature(message, key).encode("ascii"))


# --- encoding ------------------------------------------------------------------------------

def encode(message: dict[str, Any]) -> bytes:
    """The datagram of a message; ValueError when it would exceed 4 KiB."""
    data = json.dumps(message, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode("utf-8")
    if len(data) > MAX_DATAGRAM_BYTES:
        raise ValueError(f"datagram of {len(data)} bytes exceeds {MAX_DATAGRAM_BYTES}")
    return data


def _no_duplicates(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise Rejected("malformed", f"duplicate key {k!r}")
        out[k] = v
    return out


def _no_constants(name):
    raise Rejected("malformed", f"{name} is not JSON")


def decode(datagram: bytes) -> dict[str, Any]:
    """Parse a datagram into a message dict; :class:`Rejected` for oversize or malformed input."""
    if len(datagram) > MAX_DATAGRAM_BYTES:
        raise Rejected("oversize", f"{len(datagram)} bytes > {MAX_DATAGRAM_BYTES}")
    try:
        text = bytes(datagram).decode("utf-8")
        obj = json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_no_constants)
    except Rejected:
        raise
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise Rejected("malformed", type(exc).__name__) from None
    if not isinstance(obj, dict):
        raise Rejected("malformed", "not a JSON object")
    return obj


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_fields(msg: dict[str, Any]) -> None:
    """Types and ranges of every field of a v1 message (the version is checked before)."""
    mtype = msg.get("type")
    if mtype not in TYPES:
        raise Rejected("malformed", f"unknown type {mtype!r}")
    keys = set(msg)
    missing = _REQUIRED[mtype] - keys
    if missing:
        raise Rejected("malformed", f"missing {sorted(missing)}")
    extra = keys - _REQUIRED[mtype] - _OPTIONAL[mtype]
    if extra:
        raise Rejected("malformed", f"unknown field(s) {sorted(extra)}")
    seq = msg["seq"]
    if not isinstance(seq, int) or isinstance(seq, bool) or not 0 <= seq < 2 ** 63:
        raise Rejected("malformed", "seq must be a non-negative integer")
    if not _number(msg["t"]):
        raise Rejected("malformed", "t must be a finite number")
    if mtype == "gesture":
        if not isinstance(msg["gesture"], str):
            raise Rejected("malformed", "gesture must be a string")
        if not _number(msg["confidence"]) or not 0.0 <= msg["confidence"] <= 1.0:
            raise Rejected("malformed", "confidence must be a number in [0, 1]")
        user = msg.get("user")
        if user is not None:
            if not isinstance(user, dict) or set(user) - set(_USER_FIELDS) or not all(_number(v) for v in user.values()):
                raise Rejected("malformed", f"user must be an object of finite numbers {list(_USER_FIELDS)}")


# --- the receiver's checks -----------------------------------------------------------------

@dataclass
class Verifier:
    """Checks datagrams in the order of docs/protocol.md; keeps the replay state of one link.

    Freshness: ``|t - now| <= window_s`` and ``seq`` greater than the last accepted one. A
    restarted sender (seq back at 0) is accepted once its ``t`` is more than ``window_s`` after
    the last accepted datagram's ``t``: every datagram of its previous run is stale by then,
    so none can be replayed.
    """

    key: bytes | None
    insecure: bool = False
    window_s: float = TIME_WINDOW_S
    gestures: tuple[str, ...] = GESTURES
    clock: Callable[[], float] = time.time
    last_seq: int = -1
    last_t: float = -math.inf

    def __post_init__(self) -> None:
        if self.key is None and not self.insecure:
            raise ValueError("no key: give --key-file or $WAVEMAN_KEY (or --insecure to accept unsigned datagrams)")

    def check(self, datagram: bytes) -> dict[str, Any]:
        """The accepted message, or :class:`Rejected` with the reason."""
        msg = decode(datagram)
        if msg.get("v") != VERSION or isinstance(msg.get("v"), bool):
            raise Rejected("unknown_version", repr(msg.get("v"))[:40])
        if self.key is not None:
            if "sig" not in msg:
                raise Rejected("missing_signature")
            if not verify(msg, self.key):
                raise Rejected("bad_signature")
        check_fields(msg)
        now = self.clock()
        if abs(msg["t"] - now) > self.window_s:
            raise Rejected("stale", f"t is {msg['t'] - now:+.3f} s from the receiver's clock")
        if msg["seq"] <= self.last_seq and msg["t"] <= self.last_t + self.window_s:
            raise Rejected("replayed", f"seq {msg['seq']} <= last accepted {self.last_seq}")
        if msg["type"] == "gesture" and msg["gesture"] not in self.gestures:
            raise Rejected("unknown_gesture", msg["gesture"][:40])
        self.last_seq, self.last_t = msg["seq"], msg["t"]
        return msg


# --- the sender ----------------------------------------------------------------------------

def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT`` (or ``:PORT``, ``[v6]:PORT``) -> (host, port), ValueError naming the text."""
    host, sep, port = text.rpartition(":")
    if not sep:
        raise ValueError(f"address {text!r}: expected HOST:PORT")
    host = host.strip("[]") or default_host
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"address {text!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"address {text!r}: port {p} out of range")
    return host, p


class Sender:
    """Signs and sends gesture and heartbeat datagrams to one robot; ``seq`` counts up by one."""

    def __init__(self, target: tuple[str, int], key: bytes | None, *, insecure: bool = False,
                 sock: socket.socket | None = None, clock: Callable[[], float] = time.time):
        if key is None and not insecure:
            raise ValueError("no key: give --key-file or $WAVEMAN_KEY (or --insecure to send unsigned datagrams)")
        self.target = target
        self.key = key
        self.clock = clock
        self.seq = 0
        family = socket.AF_INET6 if ":" in target[0] else socket.AF_INET
        self.sock = sock or socket.socket(family, socket.SOCK_DGRAM)
        self._own_sock = sock is None

    def message(self, mtype: str, **fields: Any) -> dict[str, Any]:
        msg = {"v": VERSION, "type": mtype, "seq": self.seq, "t": round(self.clock(), 6), **fields}
        self.seq += 1
        return sign(msg, self.key) if self.key is not None else msg

    def send(self, msg: dict[str, Any]) -> dict[str, Any]:
        self.sock.sendto(encode(msg), self.target)
        return msg

    def gesture(self, gesture: str, confidence: float, user: dict[str, float] | None = None) -> dict[str, Any]:
        fields: dict[str, Any] = {"gesture": gesture, "confidence": round(float(confidence), 4)}
        if user is not None:
            fields["user"] = {k: round(float(user[k]), 3) for k in _USER_FIELDS if k in user}
        return self.send(self.message("gesture", **fields))

    def heartbeat(self) -> dict[str, Any]:
        return self.send(self.message("heartbeat"))

    def close(self) -> None:
        if self._own_sock:
            self.sock.close()
