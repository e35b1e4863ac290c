"""What WaveMan publishes, in ROS 2's terms: topic names, message types, and the conversion of a
radar frame or a decision into the fields of those messages (no DDS or bag library here).

Topics (ROS 2 names; on DDS each carries the ``rt`` prefix, e.g. ``rt/waveman/points``):

- ``/waveman/points``  ``sensor_msgs/msg/PointCloud2``, one message per radar frame, frame id
  ``waveman_radar`` (x right, y boresight, z up), float32 fields x, y, z, velocity, snr and
  amplitude;
- ``/waveman/gesture`` ``std_msgs/msg/String``, each sent gesture as the JSON line ``serve --print``
  writes;
- ``/waveman/user``    ``geometry_msgs/msg/PointStamped``, the user position of a sent gesture;
- ``/waveman/segment`` ``std_msgs/msg/String``, every decision (sent or not) as the same JSON;
- ``/waveman/truth``   ``std_msgs/msg/String`` (recordings only), a frame's ground truth as JSON
  with its ``stamp_ns``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..radar.pointcloud import PointCloud

FRAME_ID = "waveman_radar"
POINTS, GESTURE, USER, SEGMENT, TRUTH = ("/waveman/points", "/waveman/gesture", "/waveman/user",
                                         "/waveman/segment", "/waveman/truth")
#: ROS 2 topic -> ROS 2 message type
TOPIC_TYPES: dict[str, str] = {
    POINTS: "sensor_msgs/msg/PointCloud2",
    GESTURE: "std_msgs/msg/String",
    USER: "geometry_msgs/msg/PointStamped",
    SEGMENT: "std_msgs/msg/String",
    TRUTH: "std_msgs/msg/String",
}
#: PointCloud2 fields, in this order, all FLOAT32 (PointField datatype 7), one point = 24 bytes
POINT_FIELDS: tuple[str, ...] = ("x", "y", "z", "velocity", "snr", "amplitude")
FLOAT32 = 7
POINT_STEP = 4 * len(POINT_FIELDS)


def dds_topic(ros_topic: str) -> str:
    """The DDS topic name ROS 2 uses for ``ros_topic``: ``/waveman/points`` -> ``rt/waveman/points``."""
    return "rt" + ros_topic


def dds_type(ros_type: str) -> str:
    """The DDS type name ROS 2 uses: ``sensor_msgs/msg/PointCloud2`` -> ``sensor_msgs::msg::dds_::PointCloud2_``."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def stamp(seconds: float) -> tuple[int, int]:
    """(sec, nanosec) of ``builtin_interfaces/Time`` for a time in seconds (nanosecond rounding)."""
    ns = int(round(float(seconds) * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def stamp_seconds(sec: int, nanosec: int) -> float:
    return sec + nanosec * 1e-9


@dataclass(frozen=True)
class CloudFields:
    """The fields of one ``sensor_msgs/msg/PointCloud2`` (an unordered cloud: height 1)."""

    sec: int
    nanosec: int
    width: int
    data: bytes
    frame_id: str = FRAME_ID

    @property
    def point_fields(self) -> list[tuple[str, int, int, int]]:
        """(name, offset, datatype, count) of each ``sensor_msgs/PointField``."""
        return [(name, 4 * i, FLOAT32, 1) for i, name in enumerate(POINT_FIELDS)]


def cloud_fields(frame: PointCloud) -> CloudFields:
    """A frame as PointCloud2 fields: little-endian float32 rows of :data:`POINT_FIELDS`."""
    table = np.stack([getattr(frame, f) for f in POINT_FIELDS], axis=1) if len(frame) else \
        np.zeros((0, len(POINT_FIELDS)), np.float32)
    sec, nanosec = stamp(frame.timestamp)
    return CloudFields(sec, nanosec, len(frame), np.ascontiguousarray(table, dtype="<f4").tobytes())


def frame_from_cloud(names: list[str], offsets: list[int], datatypes: list[int], point_step: int, width: int,
                     height: int, data: bytes, is_bigendian: bool, timestamp: float, frame_index: int) -> PointCloud:
    """A PointCloud from a PointCloud2's fields. x, y, z are required (FLOAT32); velocity, snr and
    amplitude are read when present (else 0); range, azimuth, elevation are derived from x, y, z."""
    n = int(width) * int(height)
    where = {name: (off, dt) for name, off, dt in zip(names, offsets, datatypes)}
    missing = [f for f in ("x", "y", "z") if f not in where]
    if missing:
        raise ValueError(f"PointCloud2 without field(s) {', '.join(missing)}")
    if n and len(data) < n * point_step:
        raise ValueError(f"PointCloud2 data: {len(data)} bytes for {n} points of {point_step} bytes")
    raw = np.frombuffer(bytes(data[:n * point_step]), np.uint8).reshape(n, point_step) if n else \
        np.zeros((0, max(point_step, 1)), np.uint8)
    dtype = np.dtype(">f4" if is_bigendian else "<f4")

    def column(name: str) -> np.ndarray:
        if name not in where:
            return np.zeros(n, np.float32)
        off, dt = where[name]
        if dt != FLOAT32 or off + 4 > point_step:
            raise ValueError(f"PointCloud2 field {name!r}: expected FLOAT32 within the point, got datatype {dt} "
                             f"at offset {off}")
        return np.ascontiguousarray(raw[:, off:off + 4]).view(dtype).reshape(-1).astype(np.float32)

    cols = {f: column(f) for f in ("x", "y", "z", "velocity", "snr", "amplitude")}
    return PointCloud.from_xyz(cols["x"], cols["y"], cols["z"], cols["velocity"], cols["amplitude"],
                               snr=cols["snr"], frame_index=frame_index, timestamp=timestamp)


def decision_json(decision) -> str:
    """The decision as ``serve --print`` writes it (one JSON object, no newline)."""
    return json.dumps(decision.to_dict(), ensure_ascii=False)


def user_point(decision) -> tuple[float, float, float] | None:
    """(x, y, z) in metres of a decision's user position, radar frame, or None."""
    user = decision.user
    if not user or not all(k in user for k in ("x", "y", "z")):
        return None
    xyz = tuple(float(user[k]) for k in ("x", "y", "z"))
    return xyz if all(math.isfinite(v) for v in xyz) else None


def truth_json(frame: PointCloud, truth: dict[str, Any]) -> str:
    sec, nanosec = stamp(frame.timestamp)
    return json.dumps({"stamp_ns": sec * 1_000_000_000 + nanosec, "truth": truth}, ensure_ascii=False)
