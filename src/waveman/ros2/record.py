"""``serve --record FILE.mcap``: the ROS 2 topics written to an MCAP file (profile ``ros2``,
schemas in ``ros2msg`` encoding, messages as CDR), the layout ROS 2's own MCAP storage
plugin writes, so Foxglove, ``ros2 bag`` and ``rosbags`` read it.

Messages and their definitions come from rosbags' ROS 2 type store; ``log_time`` is the
message's source time (a frame's timestamp, a decision's detection time), so a replay and a
player see the recording's own pacing. A ``waveman`` metadata record keeps the frame period.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import messages as m
from .options import check_record

#: The ROS 2 distribution whose message definitions are written (these types are the same in all
#: current ones).
ROS_DISTRO = "ROS2_JAZZY"
INSTALL_HINT = "MCAP recording needs rosbags and mcap: pip install 'waveman[ros2]'"


def typestore():
    """rosbags' ROS 2 type store, or a ValueError naming the extra to install."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise ValueError(f"{INSTALL_HINT} ({exc})") from None
    return get_typestore(getattr(Stores, ROS_DISTRO))


class McapRecorder:
    """Writes frames (with their ground truth) and decisions to ``path``.

    Parameters
    ----------
    path
        The ``.mcap`` file to create (an existing file is refused, never overwritten).
    frame_period_s
        The source's frame period, kept as metadata for the replay.
    source
        The source spec, kept as metadata.
    """

    def __init__(self, path: str | Path, frame_period_s: float, source: str = ""):
        self.path = Path(path)
        check_record(self.path)
        self.ts = typestore()
        try:
            from mcap.writer import Writer
        except ImportError as exc:
            raise ValueError(f"{INSTALL_HINT} ({exc})") from None
        self._fh = self.path.open("xb")
        self._w = Writer(self._fh)
        self._w.start(profile="ros2", library="waveman")
        self._w.add_metadata("waveman", {"frame_period_s": repr(float(frame_period_s)), "source": source})
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        t = self.ts.types
        self._Header, self._Time = t["std_msgs/msg/Header"], t["builtin_interfaces/msg/Time"]
        self._PointField, self._Cloud = t["sensor_msgs/msg/PointField"], t["sensor_msgs/msg/PointCloud2"]
        self._String = t["std_msgs/msg/String"]
        self._Point, self._PointStamped = t["geometry_msgs/msg/Point"], t["geometry_msgs/msg/PointStamped"]

    def _channel(self, topic: str) -> int:
        if topic not in self._channels:
            ros_type = m.TOPIC_TYPES[topic]
            msgdef, _ = self.ts.generate_msgdef(ros_type, ros_version=2)
            schema = self._w.register_schema(ros_type, "ros2msg", msgdef.encode("utf-8"))
            self._channels[topic] = self._w.register_channel(topic, "cdr", schema)
            self._seq[topic] = 0
            self.counts[topic] = 0
        return self._channels[topic]

    def _write(self, topic: str, msg, time_ns: int) -> None:
        channel = self._channel(topic)
        data = bytes(self.ts.serialize_cdr(msg, m.TOPIC_TYPES[topic]))
        self._w.add_message(channel, log_time=time_ns, data=data, publish_time=time_ns, sequence=self._seq[topic])
        self._seq[topic] += 1
        self.counts[topic] += 1

    def _header(self, sec: int, nanosec: int):
        return self._Header(stamp=self._Time(sec=sec, nanosec=nanosec), frame_id=m.FRAME_ID)

    def frame(self, frame, truth=None) -> None:
        """Record one frame (and its ground truth, when the source knows it)."""
        c = m.cloud_fields(frame)
        fields = [self._PointField(name=n, offset=o, datatype=d, count=k) for n, o, d, k in c.point_fields]
        msg = self._Cloud(header=self._header(c.sec, c.nanosec), height=1, width=c.width, fields=fields,
                          is_bigendian=False, point_step=m.POINT_STEP, row_step=m.POINT_STEP * c.width,
                          data=np.frombuffer(c.data, np.uint8), is_dense=True)
        t_ns = c.sec * 1_000_000_000 + c.nanosec
        self._write(m.POINTS, msg, t_ns)
        if truth is not None:
            self._write(m.TRUTH, self._String(data=m.truth_json(frame, truth)), t_ns)

    def decision(self, decision) -> None:
        """Record a decision: every one on the segment topic, a sent one on gesture (+ user)."""
        sec, nanosec = m.stamp(decision.segment.detected_s)
        t_ns = sec * 1_000_000_000 + nanosec
        text = m.decision_json(decision)
        self._write(m.SEGMENT, self._String(data=text), t_ns)
        if decision.sent:
            self._write(m.GESTURE, self._String(data=text), t_ns)
            xyz = m.user_point(decision)
            if xyz is not None:
                point = self._Point(x=xyz[0], y=xyz[1], z=xyz[2])
                self._write(m.USER, self._PointStamped(header=self._header(sec, nanosec), point=point), t_ns)

    def close(self) -> None:
        """Finish the file: the last chunk, the index and the summary."""
        if self._fh.closed:
            return
        self._w.finish()
        self._fh.close()

    def summary(self) -> dict:
        return {"event": "recorded", "file": str(self.path), "messages": dict(self.counts)}
