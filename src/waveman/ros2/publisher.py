"""``serve --ros2``: the runtime's frames and decisions as ROS 2 topics over DDS (cyclonedds).

One :class:`Ros2Publisher` per process; the serve loop calls :meth:`frame` for each radar frame
and :meth:`decision` for each decision. Points use ROS 2's sensor-data QoS (best effort, keep
last, volatile); the gesture, user and segment topics are reliable (keep last 10).
"""

from __future__ import annotations

import time

from . import messages as m
from .dds import check_domain_id, participant, reliable_qos, require_cyclonedds, sensor_data_qos


class Ros2Publisher:
    """Publishes ``rt/waveman/points``, ``rt/waveman/gesture``, ``rt/waveman/user`` and ``rt/waveman/segment``.

    Parameters
    ----------
    domain_id
        ROS 2 domain (``ROS_DOMAIN_ID``), 0..232.
    segments
        Also publish every decision on ``rt/waveman/segment``.
    """

    def __init__(self, domain_id: int = 0, *, segments: bool = True):
        self.domain_id = check_domain_id(domain_id)
        dds = require_cyclonedds()
        from . import idl

        self._idl = idl
        self.dp = participant(self.domain_id)
        self._writers = {}
        for topic, ros_type in m.TOPIC_TYPES.items():
            if topic == m.TRUTH or (topic == m.SEGMENT and not segments):
                continue
            t = dds.topic.Topic(self.dp, m.dds_topic(topic), idl.TYPES[ros_type])
            qos = sensor_data_qos() if topic == m.POINTS else reliable_qos()
            self._writers[topic] = dds.pub.DataWriter(self.dp, t, qos=qos)
        self.counts = {topic: 0 for topic in self._writers}

    def _write(self, topic: str, sample) -> None:
        self._writers[topic].write(sample)
        self.counts[topic] += 1

    def _header(self, sec: int, nanosec: int):
        return self._idl.Header_(self._idl.Time_(sec, nanosec), m.FRAME_ID)

    def frame(self, frame, truth=None) -> None:
        """Publish one radar frame as ``sensor_msgs/msg/PointCloud2``."""
        c = m.cloud_fields(frame)
        i = self._idl
        fields = [i.PointField_(name, off, dt, count) for name, off, dt, count in c.point_fields]
        self._write(m.POINTS, i.PointCloud2_(self._header(c.sec, c.nanosec), 1, c.width, fields, False, m.POINT_STEP,
                                             m.POINT_STEP * c.width, c.data, True))

    def decision(self, decision) -> None:
        """Publish a decision: every one on the segment topic, a sent one on gesture (+ user)."""
        text = m.decision_json(decision)
        if m.SEGMENT in self._writers:
            self._write(m.SEGMENT, self._idl.String_(text))
        if not decision.sent:
            return
        self._write(m.GESTURE, self._idl.String_(text))
        xyz = m.user_point(decision)
        if xyz is not None:
            sec, nanosec = m.stamp(decision.segment.detected_s)
            self._write(m.USER, self._idl.PointStamped_(self._header(sec, nanosec), self._idl.Point_(*xyz)))

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` until every topic has a matched subscriber (a sample written
        before discovery completes reaches no one); True if they all have."""
        end = time.monotonic() + max(0.0, timeout_s)
        while True:
            if all(w.get_matched_subscriptions() for w in self._writers.values()):
                return True
            if time.monotonic() >= end:
                return False
            time.sleep(0.02)

    def close(self, flush_s: float = 1.0) -> None:
        """Wait up to ``flush_s`` for reliable subscribers to acknowledge, then drop the writers."""
        from cyclonedds.util import duration

        for topic, w in self._writers.items():
            if topic != m.POINTS and w.get_matched_subscriptions():
                w.wait_for_acks(duration(seconds=flush_s))
        self._writers.clear()
        self.dp = None
