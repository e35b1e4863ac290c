"""Gesture -> robot behaviour map (paper Section IV-A), defaults and the file that overrides them.

A behaviours file has one table per gesture it changes; gestures it does not name keep the
default; ``kind = "ignore"`` disables one::

    [wave]
    action = "greet"
    kind = "arm"
    arm_action = "high wave"      # a G1ArmActionClient action name

    [beckon]
    action = "approach"
    kind = "approach"
    stop_distance_m = 1.0
    speed_mps = 0.3

The same tables can be written as JSON (``{"wave": {"action": "greet", ...}}`` in a ``.json``
file), which any Python reads; TOML needs Python 3.11 or the ``tomli`` package (see
:mod:`waveman.robot.config`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from .config import ConfigError, from_dict, read_table_file
from .protocol import GESTURES

Kind = Literal["arm", "approach", "stop", "turn", "ignore"]


@dataclass(frozen=True)
class Behaviour:
    """What the robot does for one gesture. ``angle_deg`` > 0 turns left (counter-clockwise)."""

    action: str
    kind: Kind
    arm_action: str = "high wave"
    angle_deg: float = 0.0
    stop_distance_m: float = 1.0
    speed_mps: float = 0.3
    yaw_rate_deg_s: float = 30.0

    def __post_init__(self) -> None:
        if not self.action:
            raise ConfigError("action: must not be empty")
        for name in ("stop_distance_m", "speed_mps", "yaw_rate_deg_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0) and not (name == "stop_distance_m" and v == 0):
                raise ConfigError(f"{name}: must be positive, got {v}")
        if not math.isfinite(self.angle_deg) or abs(self.angle_deg) > 180:
            raise ConfigError(f"angle_deg: must be within +-180, got {self.angle_deg}")


DEFAULT_BEHAVIOURS: dict[str, Behaviour] = {
    "wave": Behaviour("greet", "arm", arm_action="high wave"),
    "beckon": Behaviour("approach", "approach", stop_distance_m=1.0),
    "push": Behaviour("stop", "stop"),
    "swipe_left": Behaviour("turn_left", "turn", angle_deg=30.0),
    "swipe_right": Behaviour("turn_right", "turn", angle_deg=-30.0),
}


def load_behaviours(path: str | Path | None = None) -> dict[str, Behaviour]:
    """The default map, with the tables of ``path`` (TOML, or JSON for a ``.json`` name) replacing
    the gestures they name."""
    out = dict(DEFAULT_BEHAVIOURS)
    if path is None:
        return out
    data = read_table_file(path)
    for gesture, table in data.items():
        if gesture not in GESTURES:
            raise ConfigError(f"{path}: unknown gesture {gesture!r}; allowed: {', '.join(GESTURES)}")
        out[gesture] = from_dict(Behaviour, table, section=gesture)
    return out


def user_ground_position(user: dict | None) -> tuple[float, float] | None:
    """(x_m right, y_m forward) of the reported user, radar frame = robot frame (the radar is
    mounted on the robot, looking forward); from x, y or else from range/azimuth/elevation."""
    if not user:
        return None
    if "x" in user and "y" in user:
        return float(user["x"]), float(user["y"])
    if "range_m" in user and "azimuth_deg" in user:
        r, az = float(user["range_m"]), math.radians(float(user["azimuth_deg"]))
        ground = r * math.cos(math.radians(float(user.get("elevation_deg", 0.0))))
        return ground * math.sin(az), ground * math.cos(az)
    return None


def approach_plan(behaviour: Behaviour, user: dict | None) -> tuple[float, float] | None:
    """(turn_rad, walk_m) that faces the user and stops ``stop_distance_m`` short of them.

    ``turn_rad`` > 0 is to the left; None without a usable user position.
    """
    pos = user_ground_position(user)
    if pos is None:
        return None
    x, y = pos
    distance = math.hypot(x, y)
    bearing_right = math.atan2(x, y) if distance > 0 else 0.0
    return -bearing_right, max(0.0, distance - behaviour.stop_distance_m)
