"""The ``--ros2``, ``--ros2-domain``, ``--ros2-wait-s`` and ``--record`` options that ``waveman serve``
and ``waveman dashboard`` share (``collect`` takes ``--record`` alone), checked before a source opens."""

from __future__ import annotations

import argparse
from pathlib import Path

from .dds import check_domain_id, default_domain_id, require_cyclonedds


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the four options to ``p``."""
    p.add_argument("--ros2", action="store_true", help="publish points and decisions as ROS 2 topics over DDS "
                                                        "(rt/waveman/...; needs waveman[ros2])")
    p.add_argument("--ros2-domain", type=int, metavar="N", help="ROS 2 domain id 0..232 (default $ROS_DOMAIN_ID or 0)")
    p.add_argument("--ros2-wait-s", type=float, default=0.0, metavar="S",
                   help="with --ros2: wait up to S seconds for subscribers before the first frame")
    p.add_argument("--record", metavar="FILE.mcap", help="record the same topics to an MCAP file (ROS 2 schemas)")


def domain(args: argparse.Namespace) -> int | None:
    """The checked ROS 2 domain id when ``--ros2`` is on (cyclonedds must then be installed), else None."""
    if not args.ros2:
        if args.ros2_domain is not None or args.ros2_wait_s:
            raise ValueError("--ros2-domain/--ros2-wait-s: need --ros2")
        return None
    if not args.ros2_wait_s >= 0:
        raise ValueError(f"--ros2-wait-s: must be >= 0, got {args.ros2_wait_s}")
    checked = default_domain_id() if args.ros2_domain is None else check_domain_id(args.ros2_domain)
    require_cyclonedds()
    return checked


def check_record(path: str | Path | None) -> None:
    """Refuse ``--record FILE`` unless it is a new ``.mcap`` file in an existing folder (an existing file
    is never overwritten)."""
    if path is None:
        return
    p = Path(path)
    if p.suffix != ".mcap":
        raise ValueError(f"--record {path}: expected a .mcap file name")
    if p.exists():
        raise ValueError(f"--record {path}: file exists (not overwritten)")
    if not p.parent.is_dir():
        raise ValueError(f"--record {path}: no such folder {p.parent}")
