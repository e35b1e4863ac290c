"""What the dashboard draws around the points: the radar's field of view and the P1-P6 marks.

The positions are the simulator's definition of the paper's protocol positions
(``waveman.scene.scenario.PAPER_POSITIONS``), so the page and the simulated datasets agree.
"""

from __future__ import annotations

import math
from typing import Any

from ..radar.config import RadarConfig
from ..scene.scenario import PAPER_POSITIONS


def protocol_positions() -> dict[str, tuple[float, float, str]]:
    """name -> (distance_m, azimuth_deg, posture) of P1-P6."""
    return {name: (float(d), float(az), str(posture)) for name, d, az, posture in PAPER_POSITIONS}


def room_layout(radar: RadarConfig, height_m: float | None = None) -> dict[str, Any]:
    """JSON-ready description of the radar's coverage and the protocol positions.

    The azimuth and elevation field of view is the element's half-power beamwidth
    (``RadarConfig.element_beamwidth_deg``), the range its unambiguous ``max_range``.
    """
    half_fov_deg = radar.element_beamwidth_deg / 2.0
    positions = []
    for name, (d, az_deg, posture) in protocol_positions().items():
        az = math.radians(az_deg)
        positions.append({"name": name, "distance_m": d, "azimuth_deg": az_deg, "posture": posture,
                          "x": d * math.sin(az), "y": d * math.cos(az)})
    return {
        "radar": radar.name,
        "max_range_m": radar.max_range,
        "fov_azimuth_deg": half_fov_deg,
        "fov_elevation_deg": half_fov_deg,
        "frame_period_s": radar.frame_period_s,
        "height_m": height_m,
        "positions": positions,
    }
