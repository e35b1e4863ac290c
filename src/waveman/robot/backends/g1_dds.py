"""The ``g1-dds`` backend: a Unitree G1 commanded over DDS with cyclonedds, without the SDK.

It speaks the SDK's RPC directly: each request of :mod:`waveman.robot.g1_requests` (the table
the ``unitree`` backend uses too) is a ``unitree_api::msg::dds_::Request_`` on
``rt/api/<service>/request``, answered by a ``Response_`` on ``rt/api/<service>/response``
carrying the same request id. A status code other than 0 is logged and counted; no answer
within ``timeout_s`` (code 3104) is logged, counted and halts the behaviour queue: later
behaviours are skipped until the G1 answers an API-version probe again. A sample that does not
decode, or a response to a request id not waiting, is counted and dropped. Stop requests are
always sent. cyclonedds is imported only when this backend is created.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from typing import Any, Dict, Optional, TextIO, Tuple
from xml.sax.saxutils import quoteattr

from ..behaviours import Behaviour
from ..g1_requests import (ARM, RPC_ERR_API_MISMATCH, RPC_ERR_TIMEOUT, RPC_ERRORS, RPC_OK, SPORT,
                           G1Request, behaviour_requests, stop_move, version_probe)
from .base import Backend

INSTALL_HINT = "the g1-dds backend needs cyclonedds: pip install 'waveman[ros2]' (or pip install cyclonedds==11.0.1)"
#: ROS 2's and Cyclone's largest domain id with the default port mapping
MAX_DOMAIN_ID = 232
#: log lines of dropped samples: the first few, then one per this many
DROP_LOG_EVERY = 100


def check_domain_id(domain_id: Any) -> int:
    """``domain_id`` as an int in 0..232, else a ValueError naming ``--domain``."""
    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ValueError(f"--domain {domain_id!r}: out of range; DDS's default port mapping allows 0..{MAX_DOMAIN_ID}")
    return domain_id


def _dds():
    try:
        from cyclonedds.core import Policy, Qos
        from cyclonedds.domain import Domain, DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic
        from cyclonedds.util import duration

        from . import g1_idl
    except ImportError as exc:
        raise BackendUnavailable(f"{INSTALL_HINT} ({exc})") from None
    return dict(Policy=Policy, Qos=Qos, Domain=Domain, DomainParticipant=DomainParticipant, DataWriter=DataWriter,
                DataReader=DataReader, Topic=Topic, duration=duration, idl=g1_idl)


class BackendUnavailable(RuntimeError):
    """cyclonedds is not installed here."""


def open_participant(domain_id: int, network_interface: Optional[str] = None):
    """A DomainParticipant on ``domain_id``; with ``network_interface`` (e.g. ``eth0``) Cyclone
    uses that interface only, else ``$CYCLONEDDS_URI`` / Cyclone's default configures it."""
    d = _dds()
    check_domain_id(domain_id)
    try:
        if network_interface:
            config = ("<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=%s/>"
                      "</Interfaces></General></Domain></CycloneDDS>" % quoteattr(network_interface))
            domain = d["Domain"](domain_id, config)
            return d["DomainParticipant"](domain_id), domain
        return d["DomainParticipant"](domain_id), None
    except Exception as exc:  # DDSException: a domain or interface Cyclone cannot open
        raise ValueError(f"DDS domain {domain_id}: cannot open it ({str(exc).splitlines()[0]})") from None


def rpc_qos(d):
    """Reliable, keep last 10, volatile: matches the SDK's channels (DDS default QoS)."""
    return d["Qos"](d["Policy"].Reliability.Reliable(d["duration"](seconds=1)), d["Policy"].History.KeepLast(10),
                    d["Policy"].Durability.Volatile)


class RpcClient:
    """The client side of one service's request/response topics (one call at a time)."""

    def __init__(self, d, participant, service: str, counts: Counter, on_drop):
        self.d, self.service, self.counts, self.on_drop = d, service, counts, on_drop
        idl = d["idl"]
        qos = rpc_qos(d)
        self.writer = d["DataWriter"](participant, d["Topic"](participant, idl.request_topic(service), idl.Request_),
                                      qos=qos)
        self.reader = d["DataReader"](participant, d["Topic"](participant, idl.response_topic(service),
                                                              idl.Response_), qos=qos)
        self._last_id = 0

    def matched(self) -> bool:
        return bool(self.writer.get_matched_subscriptions()) and bool(self.reader.get_matched_publications())

    def _next_id(self) -> int:
        self._last_id = max(self._last_id + 1, time.monotonic_ns())  # as the SDK, but never repeated
        return self._last_id

    def call(self, request: G1Request, timeout_s: float) -> Tuple[int, str]:
        """(status code, data) of ``request``; 3104 when no answer came within ``timeout_s``."""
        idl = self.d["idl"]
        rid = self._next_id()
        header = idl.RequestHeader_(idl.RequestIdentity_(rid, request.api_id), idl.RequestLease_(0),
                                    idl.RequestPolicy_(0, False))
        self.writer.write(idl.Request_(header, request.parameter, []))
        end = time.monotonic() + timeout_s
        while True:
            answer = self._take(rid, request.api_id)
            if answer is not None:
                return answer
            if time.monotonic() >= end:
                return RPC_ERR_TIMEOUT, ""
            time.sleep(0.002)

    def _take(self, rid: int, api_id: int) -> Optional[Tuple[int, str]]:
        """Drain the response queue; the answer to ``rid`` if it came (others are dropped)."""
        answer = None
        while True:
            try:
                samples = self.reader.take(N=1)
            except Exception as exc:  # a sample that does not decode as Response_ (it is taken: gone)
                self.on_drop("malformed", self.service, f"{type(exc).__name__}: {exc}"[:160])
                continue
            if not samples:
                return answer
            s = samples[0]
            identity = getattr(getattr(s, "header", None), "identity", None)
            if identity is None:  # an invalid sample (e.g. a disposal notice): no data
                continue
            if identity.id != rid or answer is not None:
                self.on_drop("unknown_id", self.service, f"response to request id {identity.id}")
                continue
            if identity.api_id != api_id:
                answer = (RPC_ERR_API_MISMATCH, "")
                self.on_drop("api_mismatch", self.service, f"api_id {identity.api_id} for a request of {api_id}")
                continue
            answer = (int(s.header.status.code), s.data)


class G1DdsBackend(Backend):
    """Drives a G1 through its ``sport`` (loco) and ``arm`` services over DDS.

    Parameters
    ----------
    out
        Where action records and error lines go (JSON lines; stdout by default).
    domain_id
        DDS domain of the robot (the SDK's ``ChannelFactoryInitialize(0, ...)``: 0).
    network_interface
        The interface toward the robot (e.g. ``eth0``); None: Cyclone's configuration.
    timeout_s
        How long one request waits for its answer.
    discovery_s
        How long to wait at start for the robot's services to be discovered.
    """

    name = "g1-dds"

    def __init__(self, out: Optional[TextIO] = None, domain_id: int = 0, network_interface: Optional[str] = None,
                 timeout_s: float = 1.0, discovery_s: float = 2.0):
        super().__init__(out)
        if not timeout_s > 0:
            raise ValueError(f"timeout_s: must be positive, got {timeout_s}")
        self.domain_id = check_domain_id(domain_id)
        self.timeout_s = float(timeout_s)
        d = _dds()
        self.participant, self._domain = open_participant(domain_id, network_interface)
        self.counts: Counter = Counter()
        self.halted = False
        self.last_error: Optional[Dict[str, Any]] = None
        self._lock = threading.Lock()
        self.clients = {s: RpcClient(d, self.participant, s, self.counts, self._dropped) for s in (SPORT, ARM)}
        end = time.monotonic() + discovery_s
        while not all(c.matched() for c in self.clients.values()) and time.monotonic() < end:
            time.sleep(0.02)
        missing = [s for s, c in self.clients.items() if not c.matched()]
        if missing:
            self.emit({"event": "g1_not_found", "services": missing, "domain_id": domain_id,
                       "waited_s": discovery_s})

    def _dropped(self, reason: str, service: str, detail: str) -> None:
        self.counts[reason] += 1
        n = self.counts[reason]
        if n <= 5 or n % DROP_LOG_EVERY == 0:
            self.emit({"event": "g1_dropped", "reason": reason, "service": service, "detail": detail, "count": n})

    def call(self, request: G1Request) -> int:
        """Send one request and check its answer; the status code (logged and counted unless 0)."""
        code, _ = self.clients[request.service].call(request, self.timeout_s)
        self.counts["requests"] += 1
        if code == RPC_OK:
            self.counts["ok"] += 1
            return code
        kind = "timeout" if code == RPC_ERR_TIMEOUT else "error"
        self.counts[kind] += 1
        self.last_error = {"service": request.service, "api_id": request.api_id, "code": code,
                           "error": RPC_ERRORS.get(code, "unknown code")}
        self.emit({"event": f"g1_{kind}", **self.last_error, "parameter": request.parameter})
        return code

    def act(self, behaviour: Behaviour, record: Dict[str, Any]) -> None:
        with self._lock:
            requests = behaviour_requests(behaviour, record)
            if self.halted and requests and not self._resume():
                self.counts["skipped"] += 1
                record["skipped"] = "g1 not answering (halted)"
                return
            record["g1"] = []
            for request in requests:
                code = self.call(request)
                record["g1"].append({"service": request.service, "api_id": request.api_id, "code": code})
                if code == RPC_ERR_TIMEOUT:
                    self.halted = True
                    self.emit({"event": "g1_halted", "reason": "timeout", "timeout_s": self.timeout_s})
                    break

    def _resume(self) -> bool:
        """While halted: probe the API version; True (and resume) once the G1 answers."""
        code = self.call(version_probe(SPORT))
        if code == RPC_OK:
            self.halted = False
            self.emit({"event": "g1_resumed"})
        return not self.halted

    def halt(self, reason: str) -> None:
        with self._lock:
            self.call(stop_move())  # always sent, halted or not

    def report(self, record: Dict[str, Any]) -> None:
        self.emit(record)

    def state(self) -> Dict[str, Any]:
        """``{"event": "state", "backend", "halted", "counts", "last_error"}`` (``--state-http``)."""
        return {"event": "state", "backend": self.name, "domain_id": self.domain_id, "halted": self.halted,
                "counts": dict(self.counts), "last_error": self.last_error}

    def close(self) -> None:
        self.emit({"event": "g1_summary", **self.state()})
        self.clients.clear()
        self.participant = None

