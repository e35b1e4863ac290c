"""DDS plumbing shared by the ROS 2 publisher and the G1 backend: the optional import, the
domain id check, the QoS profiles and a loopback-only Cyclone DDS configuration."""

from __future__ import annotations

import os

#: ROS 2's largest domain id with the default RTPS port mapping (7400 + 250 * id + offsets must
#: stay below 65535); 0..101 also stays clear of Linux's ephemeral ports.
MAX_DOMAIN_ID = 232
INSTALL_HINT = "DDS needs cyclonedds: pip install 'waveman[ros2]'"

#: Cyclone DDS on the loopback interface only, discovery by unicast to 127.0.0.1 (the loopback
#: interface has no multicast): what the tests use, and what ``--ros2`` on one computer needs.
LOOPBACK_CONFIG = (
    '<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface address="127.0.0.1"/>'
    '</Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery>'
    '<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>'
    '<Peers><Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>'
)


def check_domain_id(domain_id, what: str = "--ros2-domain") -> int:
    """``domain_id`` as an int within 0..232, else a ValueError that names ``what``."""
    try:
        value = int(domain_id)
    except (TypeError, ValueError):
        raise ValueError(f"{what} {domain_id!r}: not an integer") from None
    if isinstance(domain_id, float) and domain_id != value or not 0 <= value <= MAX_DOMAIN_ID:
        raise ValueError(f"{what} {domain_id}: out of range; ROS 2's default port mapping allows 0..{MAX_DOMAIN_ID} "
                         f"(0..101 stays clear of Linux's ephemeral ports)")
    return value


def default_domain_id() -> int:
    """``$ROS_DOMAIN_ID`` (checked), else 0 as in ROS 2."""
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    return check_domain_id(text, "ROS_DOMAIN_ID") if text else 0


def require_cyclonedds():
    """The ``cyclonedds`` package, or a ValueError that says what to install (a one-line CLI error)."""
    try:
        import cyclonedds.core  # noqa: F401
        import cyclonedds.domain  # noqa: F401
        import cyclonedds.pub  # noqa: F401
        import cyclonedds.sub  # noqa: F401
        import cyclonedds.topic  # noqa: F401
    except ImportError as exc:
        raise ValueError(f"{INSTALL_HINT} ({exc})") from None
    import cyclonedds

    return cyclonedds


def participant(domain_id: int):
    """A DomainParticipant on ``domain_id`` (configured by ``$CYCLONEDDS_URI`` as Cyclone does);
    a domain Cyclone cannot open is a ValueError."""
    dds = require_cyclonedds()
    check_domain_id(domain_id)
    try:
        return dds.domain.DomainParticipant(domain_id)
    except dds.core.DDSException as exc:
        raise ValueError(f"DDS domain {domain_id}: cannot open it ({str(exc).splitlines()[0]})") from None


def sensor_data_qos():
    """ROS 2's ``rmw_qos_profile_sensor_data``: best effort, keep last 5, volatile."""
    from cyclonedds.core import Policy, Qos

    return Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile)


def reliable_qos(depth: int = 10):
    """Reliable, keep last ``depth``, volatile (the default of ROS 2 and of the Unitree SDK's channels)."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    return Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(depth),
               Policy.Durability.Volatile)
