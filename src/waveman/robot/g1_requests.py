"""The one table of what each behaviour asks a Unitree G1: (service, API id, JSON parameter).

Both G1 backends use it: ``g1-dds`` writes these requests on ``rt/api/<service>/request``
itself, ``unitree`` hands them to the SDK client method that builds the same request, so the
two cannot send different things for one behaviour. Ids, names and parameter layouts are those
of the public ``unitree_sdk2_python`` (``g1/loco/g1_loco_client.py``,
``g1/arm/g1_arm_action_client.py``); the parameter strings are ``json.dumps`` of the same dicts,
as the SDK writes them. Standard library only.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Dict, List

from .behaviours import Behaviour

SPORT, ARM = "sport", "arm"
#: API versions the SDK's clients announce
API_VERSION = {SPORT: "1.0.0.0", ARM: "1.0.0.14"}
#: internal API id (below 100) every SDK server answers with its API version
API_ID_VERSION = 1
# loco (``sport``) API ids
LOCO_GET_FSM_ID, LOCO_GET_FSM_MODE, LOCO_GET_BALANCE_MODE = 7001, 7002, 7003
LOCO_GET_SWING_HEIGHT, LOCO_GET_STAND_HEIGHT = 7004, 7005
LOCO_SET_FSM_ID, LOCO_SET_BALANCE_MODE, LOCO_SET_SWING_HEIGHT = 7101, 7102, 7103
LOCO_SET_STAND_HEIGHT, LOCO_SET_VELOCITY, LOCO_SET_ARM_TASK = 7104, 7105, 7106
# arm API ids
ARM_EXECUTE_ACTION, ARM_GET_ACTION_LIST = 7106, 7107

#: ``G1ArmActionClient``'s ``action_map``
ARM_ACTION_IDS: Dict[str, int] = {
    "release arm": 99, "two-hand kiss": 11, "left kiss": 12, "right kiss": 13, "hands up": 15, "clap": 17,
    "high five": 18, "hug": 19, "heart": 20, "right heart": 21, "reject": 22, "right hand up": 23, "x-ray": 24,
    "face wave": 25, "high wave": 26, "shake hand": 27,
}

#: RPC status codes (``unitree_sdk2py/rpc/internal.py``)
RPC_OK = 0
RPC_ERRORS: Dict[int, str] = {
    3001: "unknown", 3102: "client send", 3103: "client API not registered", 3104: "client API timeout",
    3105: "client API mismatch", 3106: "client data", 3107: "client lease invalid", 3201: "server send",
    3202: "server internal", 3203: "server API not implemented", 3204: "server parameter",
    3205: "server lease denied", 3206: "server lease missing", 3207: "server lease exists",
}
RPC_ERR_TIMEOUT, RPC_ERR_API_MISMATCH = 3104, 3105
RPC_ERR_NOT_IMPLEMENTED, RPC_ERR_PARAMETER = 3203, 3204
#: decimals kept of a velocity (m/s, rad/s) or a duration (s) in a request
DECIMALS = 6


@dataclass(frozen=True)
class G1Request:
    """One request: ``parameter`` is the JSON string the SDK's client method writes."""

    service: str
    api_id: int
    parameter: str

    def params(self) -> Dict[str, Any]:
        return json.loads(self.parameter)


def set_velocity(vx: float, vy: float, omega: float, duration_s: float = 1.0) -> G1Request:
    """``LocoClient.SetVelocity(vx, vy, omega, duration)``: m/s forward, m/s left, rad/s left."""
    velocity = [round(float(v), DECIMALS) + 0.0 for v in (vx, vy, omega)]
    return G1Request(SPORT, LOCO_SET_VELOCITY,
                     json.dumps({"velocity": velocity, "duration": round(float(duration_s), DECIMALS)}))


def stop_move() -> G1Request:
    """``LocoClient.StopMove()``: set velocity to zeros for the default 1 s."""
    return set_velocity(0.0, 0.0, 0.0, 1.0)


def execute_action(action_id: int) -> G1Request:
    """``G1ArmActionClient.ExecuteAction(action_id)``."""
    return G1Request(ARM, ARM_EXECUTE_ACTION, json.dumps({"data": int(action_id)}))


def version_probe(service: str) -> G1Request:
    """The SDK's ``GetServerApiVersion``: API id 1 with ``{}`` (answered by every server)."""
    return G1Request(service, API_ID_VERSION, "{}")


def behaviour_requests(behaviour: Behaviour, record: Dict[str, Any]) -> List[G1Request]:
    """The requests that perform ``behaviour`` for the action ``record`` of :meth:`Backend.execute`.

    An arm action is ExecuteAction(id); a turn is SetVelocity(0, 0, +-yaw rate, angle / rate);
    an approach walks straight toward the user, SetVelocity(v cos b, v sin b, 0, distance / v)
    with b the user's bearing left of forward; stop is StopMove(). An approach without a user
    position, or a zero turn, sends nothing.
    """
    if behaviour.kind == "arm":
        if behaviour.arm_action not in ARM_ACTION_IDS:
            raise ValueError(f"arm_action {behaviour.arm_action!r}: not one of {sorted(ARM_ACTION_IDS)}")
        return [execute_action(ARM_ACTION_IDS[behaviour.arm_action])]
    if behaviour.kind == "stop":
        return [stop_move()]
    if behaviour.kind == "turn":
        turn = math.radians(record.get("turn_deg", 0.0))
        rate = math.radians(behaviour.yaw_rate_deg_s)
        return [set_velocity(0.0, 0.0, math.copysign(rate, turn), abs(turn) / rate)] if turn else []
    if behaviour.kind == "approach" and record.get("walk_m"):
        left = math.radians(record["turn_deg"])
        v = behaviour.speed_mps
        return [set_velocity(v * math.cos(left), v * math.sin(left), 0.0, record["walk_m"] / v)]
    return []
