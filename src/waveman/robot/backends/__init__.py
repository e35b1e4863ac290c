"""Robot backends: what an accepted, mapped gesture does. ``log`` prints, ``sim`` moves a
simulated robot, ``unitree`` drives a Unitree G1 through unitree_sdk2py, ``g1-dds`` drives it over
DDS without the SDK."""

from __future__ import annotations

from typing import TextIO

from .base import Backend
from .g1_dds import G1DdsBackend
from .log import LogBackend
from .sim import SimBackend
from .unitree import UnitreeBackend

__all__ = ["BACKENDS", "Backend", "create_backend"]

BACKENDS = ("log", "sim", "unitree", "g1-dds")


def create_backend(name: str, *, out: TextIO | None = None, print_state: bool = False,
                   network_interface: str | None = None, domain_id: int = 0, timeout_s: float = 1.0) -> Backend:
    """A backend by name (``log``, ``sim``, ``unitree``, ``g1-dds``); ``domain_id`` and
    ``timeout_s`` (per request) are the g1-dds backend's."""
    if name == "log":
        return LogBackend(out)
    if name == "sim":
        return SimBackend(out, print_state=print_state)
    if name == "unitree":
        return UnitreeBackend(out, network_interface=network_interface)
    if name == "g1-dds":
        return G1DdsBackend(out, domain_id=domain_id, network_interface=network_interface, timeout_s=timeout_s)
    raise ValueError(f"--backend {name!r}: expected one of {', '.join(BACKENDS)}")
