"""``waveman robot-sim --dds``: a fake Unitree G1 on DDS that answers the ``sport`` (loco) and
``arm`` requests the way the SDK's RPC server does.

It answers each request with the request's identity and a status code: API id 1 gives the
service's API version; an API the service does not implement gives 3203; a parameter that is
not the JSON the SDK's client writes gives 3204. It keeps the robot's state (FSM id, velocity
command, arm task, last arm action) and prints each request as one JSON line. It can be told
to fail (answer a given code), to stall (never answer), or to add noise (an undecodable sample
and a response to an unknown request id before each answer). Needs cyclonedds; no numpy.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from typing import Any, Dict, Optional, TextIO, Tuple

from .g1_requests import (API_ID_VERSION, API_VERSION, ARM, ARM_ACTION_IDS, ARM_EXECUTE_ACTION,
                          ARM_GET_ACTION_LIST, LOCO_GET_FSM_ID, LOCO_SET_ARM_TASK, LOCO_SET_FSM_ID,
                          LOCO_SET_STAND_HEIGHT, LOCO_SET_VELOCITY, RPC_ERR_NOT_IMPLEMENTED, RPC_ERR_PARAMETER, SPORT)

#: FSM ids ``SetFsmId`` accepts (ZeroTorque, Damp, Sit, Start, Lie2StandUp, Squat2StandUp)
FSM_IDS = (0, 1, 3, 500, 702, 706)


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class G1State:
    """What the fake robot was told; :meth:`handle` is the SDK server's request handler."""

    def __init__(self) -> None:
        self.fsm_id = 500
        self.velocity = [0.0, 0.0, 0.0]
        self.duration_s = 0.0
        self.arm_task: Optional[int] = None
        self.last_arm_action: Optional[int] = None
        self.stand_height: Optional[float] = None

    def to_dict(self) -> Dict[str, Any]:
        return {"fsm_id": self.fsm_id, "velocity": list(self.velocity), "duration_s": self.duration_s,
                "arm_task": self.arm_task, "last_arm_action": self.last_arm_action}

    def handle(self, service: str, api_id: int, parameter: str) -> Tuple[int, str]:
        """(code, data) for one request, as ``unitree_sdk2py.rpc.server.Server`` would answer."""
        if api_id == API_ID_VERSION:
            return 0, API_VERSION[service]
        handler = {(SPORT, LOCO_SET_VELOCITY): self._set_velocity, (SPORT, LOCO_SET_FSM_ID): self._set_fsm,
                   (SPORT, LOCO_GET_FSM_ID): self._get_fsm, (SPORT, LOCO_SET_ARM_TASK): self._arm_task,
                   (SPORT, LOCO_SET_STAND_HEIGHT): self._stand_height,
                   (ARM, ARM_EXECUTE_ACTION): self._execute, (ARM, ARM_GET_ACTION_LIST): self._action_list,
                   }.get((service, api_id))
        if handler is None:
            return RPC_ERR_NOT_IMPLEMENTED, ""
        try:
            p = json.loads(parameter)
        except ValueError:
            return RPC_ERR_PARAMETER, ""
        if not isinstance(p, dict):
            return RPC_ERR_PARAMETER, ""
        return handler(p)

    def _set_velocity(self, p: Dict[str, Any]) -> Tuple[int, str]:
        v, d = p.get("velocity"), p.get("duration")
        if not (isinstance(v, list) and len(v) == 3 and all(map(_number, v)) and _number(d) and d >= 0):
            return RPC_ERR_PARAMETER, ""
        self.velocity, self.duration_s = [float(x) for x in v], float(d)
        return 0, ""

    def _set_fsm(self, p: Dict[str, Any]) -> Tuple[int, str]:
        if p.get("data") not in FSM_IDS or isinstance(p.get("data"), bool):
            return RPC_ERR_PARAMETER, ""
        self.fsm_id = int(p["data"])
        return 0, ""

    def _get_fsm(self, p: Dict[str, Any]) -> Tuple[int, str]:
        return 0, json.dumps({"data": self.fsm_id})

    def _arm_task(self, p: Dict[str, Any]) -> Tuple[int, str]:
        if p.get("data") not in (0, 1, 2, 3) or isinstance(p.get("data"), bool):
            return RPC_ERR_PARAMETER, ""
        self.arm_task = int(p["data"])
        return 0, ""

    def _stand_height(self, p: Dict[str, Any]) -> Tuple[int, str]:
        if not _number(p.get("data")):
            return RPC_ERR_PARAMETER, ""
        self.stand_height = float(p["data"])
        return 0, ""

    def _execute(self, p: Dict[str, Any]) -> Tuple[int, str]:
        if p.get("data") not in ARM_ACTION_IDS.values() or isinstance(p.get("data"), bool):
            return RPC_ERR_PARAMETER, ""
        self.last_arm_action = int(p["data"])
        return 0, ""

    def _action_list(self, p: Dict[str, Any]) -> Tuple[int, str]:
        return 0, json.dumps(ARM_ACTION_IDS)


class FakeG1:
    """The fake's DDS side: serves both services until :meth:`close`.

    Parameters
    ----------
    domain_id
        DDS domain to serve on.
    fail_code
        Answer every request (of ``fail_api`` only, when given) with this status code.
    stall
        Never answer (requests of ``fail_api`` only, when given).
    noise
        Before each answer, write a malformed sample and a response to an unknown request id.
    out
        Where each request is printed as a JSON line.
    """

    def __init__(self, domain_id: int = 0, *, fail_code: Optional[int] = None, fail_api: Optional[int] = None,
                 stall: bool = False, noise: bool = False, out: Optional[TextIO] = None):
        from .backends.g1_dds import _dds, open_participant, rpc_qos

        self.d = d = _dds()
        self.fail_code, self.fail_api, self.stall, self.noise = fail_code, fail_api, stall, noise
        self.out = out if out is not None else sys.stdout
        self.state = G1State()
        self.participant, self._domain = open_participant(domain_id)
        idl = d["idl"]
        qos = rpc_qos(d)
        self.readers, self.writers = {}, {}
        for s in (SPORT, ARM):
            self.readers[s] = d["DataReader"](self.participant, d["Topic"](self.participant, idl.request_topic(s),
                                                                          idl.Request_), qos=qos)
            self.writers[s] = d["DataWriter"](self.participant, d["Topic"](self.participant, idl.response_topic(s),
                                                                          idl.Response_), qos=qos)
        self.requests = 0
        self._stop = threading.Event()

    def emit(self, record: Dict[str, Any]) -> None:
        self.out.write(json.dumps(record) + "\n")
        self.out.flush()

    def _targets(self, api_id: int) -> bool:
        return self.fail_api is None or api_id == self.fail_api

    def serve_once(self) -> int:
        """Answer the requests waiting now; how many there were."""
        idl = self.d["idl"]
        n = 0
        for service, reader in self.readers.items():
            while True:
                try:
                    taken = reader.take(N=1)
                except Exception:  # a request sample that does not decode: dropped
                    self.emit({"event": "malformed_request", "service": service})
                    continue
                if not taken:
                    break
                req = taken[0]
                identity = getattr(getattr(req, "header", None), "identity", None)
                if identity is None:
                    continue
                n += 1
                self.requests += 1
                api_id = int(identity.api_id)
                if self.stall and self._targets(api_id):
                    code, data, answered = None, "", False
                elif self.fail_code is not None and self._targets(api_id):
                    code, data, answered = self.fail_code, "", True
                else:
                    (code, data), answered = self.state.handle(service, api_id, req.parameter), True
                self.emit({"event": "request", "service": service, "id": identity.id, "api_id": api_id,
                           "parameter": req.parameter, "code": code, "answered": answered,
                           "state": self.state.to_dict()})
                if not answered or req.header.policy.noreply:
                    continue
                writer = self.writers[service]
                if self.noise:
                    self._write_malformed(writer, identity)
                    writer.write(idl.Response_(idl.ResponseHeader_(idl.RequestIdentity_(identity.id + 7919, api_id),
                                                                   idl.ResponseStatus_(0)), "", []))
                writer.write(idl.Response_(idl.ResponseHeader_(idl.RequestIdentity_(identity.id, api_id),
                                                               idl.ResponseStatus_(code)), data, []))
        return n

    def _write_malformed(self, writer, identity) -> None:
        """A Response_ for this very request whose ``data`` is not UTF-8: valid CDR (Cyclone's own
        check passes it on), but no Response_ decodes from it."""
        from cyclonedds._clayer import ddspy_write  # raw bytes, past the typed write (test noise only)

        idl = self.d["idl"]
        good = idl.Response_(idl.ResponseHeader_(idl.RequestIdentity_(identity.id, identity.api_id),
                                                 idl.ResponseStatus_(0)), "ok", []).serialize()
        ddspy_write(writer._ref, good.replace(b"ok\x00", b"\xff\xfe\x00"))

    def serve(self, duration_s: Optional[float] = None, poll_s: float = 0.002) -> None:
        end = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop.is_set() and (end is None or time.monotonic() < end):
            if not self.serve_once():
                time.sleep(poll_s)

    def close(self) -> None:
        self._stop.set()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dds", action="store_true", help="serve the G1's sport and arm RPC over DDS (the only mode)")
    p.add_argument("--domain", type=int, default=0, help="DDS domain id 0..232 (default 0, as the SDK)")
    p.add_argument("--fail-code", type=int, metavar="CODE", help="answer requests with this status code (e.g. 3202)")
    p.add_argument("--fail-api", type=int, metavar="API_ID", help="fail or stall only requests of this API id")
    p.add_argument("--stall", action="store_true", help="never answer (the client times out)")
    p.add_argument("--noise", action="store_true",
                   help="before each answer send a malformed sample and a response to an unknown request id")
    p.add_argument("--duration-s", type=float, help="exit after this many seconds (default: until interrupted)")


def register(subparsers) -> None:
    p = subparsers.add_parser("robot-sim", help="a fake Unitree G1 on DDS (for the g1-dds backend)",
                              description="Answer the G1's sport and arm RPC requests over DDS as the SDK's server "
                                          "would, keep the robot's state, and fail or stall on demand.")
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .backends.g1_dds import check_domain_id

    if not args.dds:
        raise ValueError("--dds: robot-sim has only the DDS mode; pass --dds")
    check_domain_id(args.domain)
    if args.fail_code is not None and args.stall:
        raise ValueError("--fail-code/--stall: choose one")
    if args.fail_api is not None and args.fail_code is None and not args.stall:
        raise ValueError("--fail-api: needs --fail-code or --stall")
    if args.duration_s is not None and not args.duration_s > 0:
        raise ValueError(f"--duration-s: must be positive, got {args.duration_s}")
    fake = FakeG1(args.domain, fail_code=args.fail_code, fail_api=args.fail_api, stall=args.stall, noise=args.noise)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: fake.close())
    fake.emit({"event": "ready", "domain_id": args.domain, "services": [SPORT, ARM]})
    try:
        fake.serve(args.duration_s)
    except KeyboardInterrupt:
        pass
    fake.emit({"event": "summary", "requests": fake.requests, "state": fake.state.to_dict()})
    return 0


def main(argv=None) -> int:
    """``python -m waveman.robot.g1_fake --dds ...`` (imports only the robot package)."""
    p = argparse.ArgumentParser(prog="python -m waveman.robot.g1_fake", description="A fake Unitree G1 on DDS.")
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return run(args)
    except (ValueError, RuntimeError) as exc:
        print(f"waveman robot-sim: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
