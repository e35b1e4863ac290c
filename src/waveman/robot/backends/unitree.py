"""The ``unitree`` backend: a Unitree G1 through ``unitree_sdk2py`` (LocoClient, G1ArmActionClient).

The SDK is the public repository ``unitreerobotics/unitree_sdk2_python`` installed on the
robot's computer; PyPI's ``unitree-sdk2`` is another package without the ``g1`` module. It is
imported only when this backend is chosen, with a message that says what to install.

Motions come from the table in :mod:`waveman.robot.g1_requests` (the one ``g1-dds`` uses): an
arm action is ``G1ArmActionClient.ExecuteAction(id)``; a turn is ``LocoClient.SetVelocity(0, 0,
omega, duration)``; an approach walks straight toward the user (``SetVelocity(vx, vy, 0,
duration)`` in the robot frame: x forward, y left), the heading is left as it is; stop is
``StopMove()``, the SDK's name for ``SetVelocity(0, 0, 0, 1)``.
"""

from __future__ import annotations

from typing import Any, TextIO

from ..behaviours import Behaviour
from ..g1_requests import (ARM, ARM_ACTION_IDS, ARM_EXECUTE_ACTION, LOCO_SET_VELOCITY, SPORT, G1Request,
                           behaviour_requests, stop_move)
from .base import Backend

INSTALL_HINT = ("the unitree backend needs unitree_sdk2py from https://github.com/unitreerobotics/"
                "unitree_sdk2_python (pip install it from a clone on the robot's computer; PyPI's "
                "'unitree-sdk2' is a different package without the g1 module). Use --backend sim to try "
                "the bridge without a robot.")


class BackendUnavailable(RuntimeError):
    """A backend's driver is not installed here."""


def _import_sdk():
    try:
        from unitree_sdk2py.core.channel import ChannelFactoryInitialize
        from unitree_sdk2py.g1.arm import g1_arm_action_client as arm
        from unitree_sdk2py.g1.loco.g1_loco_client import LocoClient
    except ImportError as exc:
        raise BackendUnavailable(f"{INSTALL_HINT} ({exc})") from None
    return ChannelFactoryInitialize, LocoClient, arm


class UnitreeBackend(Backend):
    name = "unitree"

    def __init__(self, out: TextIO | None = None, network_interface: str | None = None, timeout_s: float = 10.0):
        super().__init__(out)
        init, loco_cls, arm_mod = _import_sdk()
        if network_interface:
            init(0, network_interface)
        else:
            init(0)
        self.loco = loco_cls()
        self.loco.SetTimeout(timeout_s)
        self.loco.Init()
        self.arm = arm_mod.G1ArmActionClient()
        self.arm.SetTimeout(timeout_s)
        self.arm.Init()
        self.action_ids = dict(ARM_ACTION_IDS)  # g1_requests' table: the ids g1-dds sends too

    def act(self, behaviour: Behaviour, record: dict[str, Any]) -> None:
        for request in behaviour_requests(behaviour, record):  # the table g1-dds uses too
            self.call(request)

    def call(self, request: G1Request) -> int:
        """Send ``request`` through the SDK client method that builds it; the SDK's status code."""
        p = request.params()
        if request == stop_move():
            return self.loco.StopMove()  # the SDK's name for this very request
        if (request.service, request.api_id) == (SPORT, LOCO_SET_VELOCITY):
            return self.loco.SetVelocity(*p["velocity"], p["duration"])
        if (request.service, request.api_id) == (ARM, ARM_EXECUTE_ACTION):
            return self.arm.ExecuteAction(p["data"])
        raise ValueError(f"no SDK method for {request.service} API {request.api_id}")

    def halt(self, reason: str) -> None:
        self.call(stop_move())

    def close(self) -> None:
        try:
            self.call(stop_move())
        except Exception:  # the link may already be gone at shutdown
            pass
