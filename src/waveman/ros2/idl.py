"""ROS 2 message types as Cyclone DDS IDL structs, under the DDS type names ROS 2 uses
(``pkg::msg::dds_::Type_``), field for field as in the ``.msg`` definitions, so a stock ROS 2
node (rmw_cyclonedds or rmw_fastrtps) decodes them. Final (plain CDR) types: cyclonedds writes
them with the XCDR1 little-endian encapsulation, as ROS 2 does.

This module imports cyclonedds; :func:`waveman.ros2.dds.require_cyclonedds` imports it with a
message naming the extra to install. (No ``from __future__ import annotations``: cyclonedds reads
the field annotations as types.)
"""


from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32


@dataclass
class Time_(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header_(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time_
    frame_id: str


@dataclass
class String_(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


@dataclass
class PointField_(IdlStruct, typename="sensor_msgs::msg::dds_::PointField_"):
    name: str
    offset: uint32
    datatype: uint8
    count: uint32


@dataclass
class PointCloud2_(IdlStruct, typename="sensor_msgs::msg::dds_::PointCloud2_"):
    header: Header_
    height: uint32
    width: uint32
    fields: sequence[PointField_]
    is_bigendian: bool
    point_step: uint32
    row_step: uint32
    data: sequence[uint8]
    is_dense: bool


@dataclass
class Point_(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class PointStamped_(IdlStruct, typename="geometry_msgs::msg::dds_::PointStamped_"):
    header: Header_
    point: Point_


#: ROS 2 message type -> IDL struct
TYPES = {
    "std_msgs/msg/String": String_,
    "sensor_msgs/msg/PointCloud2": PointCloud2_,
    "geometry_msgs/msg/PointStamped": PointStamped_,
}
