"""A ROS 2-style subscriber in its own process: DDS readers on WaveMan's topics under ROS 2's
type names; each sample's raw CDR bytes are decoded with rosbags (not with WaveMan's types).

``python subscriber.py DOMAIN GESTURES TIMEOUT_S OUT.json``: prints ``ready`` once its readers
exist, stops after GESTURES gesture messages (and a quiet 0.5 s) or TIMEOUT_S, writes OUT.json.
"""

import json
import sys
import time

from cyclonedds._clayer import ddspy_take
from cyclonedds.core import InstanceState, Policy, Qos, SampleState, ViewState
from cyclonedds.domain import DomainParticipant
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from rosbags.typesys import Stores, get_typestore

from waveman.ros2 import idl, messages as m


def main():
    domain, want, timeout_s, out = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
    ts = get_typestore(Stores.ROS2_HUMBLE)
    dp = DomainParticipant(domain)
    readers = {}
    for topic in (m.POINTS, m.GESTURE, m.USER, m.SEGMENT):
        ros_type = m.TOPIC_TYPES[topic]
        t = Topic(dp, m.dds_topic(topic), idl.TYPES[ros_type])
        assert idl.TYPES[ros_type].__idl_typename__ == m.dds_type(ros_type)  # e.g. sensor_msgs::msg::dds_::PointCloud2_
        reliability = Policy.Reliability.BestEffort if topic == m.POINTS else Policy.Reliability.Reliable(0)
        readers[topic] = (DataReader(dp, t, qos=Qos(reliability, Policy.History.KeepLast(5000))), ros_type)
    print("ready", flush=True)
    got = {topic: [] for topic in readers}
    end = time.monotonic() + timeout_s
    done_at = None
    mask = SampleState.Any | ViewState.Any | InstanceState.Any
    while time.monotonic() < end and (done_at is None or time.monotonic() < done_at):
        for topic, (reader, ros_type) in readers.items():
            for data, info in ddspy_take(reader._ref, mask, 100):
                if info.valid_data:
                    got[topic].append(to_json(ts.deserialize_cdr(data, ros_type), ros_type))
        if done_at is None and len(got[m.GESTURE]) >= want:
            done_at = time.monotonic() + 0.5
        time.sleep(0.002)
    with open(out, "w") as fh:
        json.dump(got, fh)


def to_json(msg, ros_type):
    if ros_type == "std_msgs/msg/String":
        return msg.data
    if ros_type == "geometry_msgs/msg/PointStamped":
        return {"frame_id": msg.header.frame_id, "xyz": [msg.point.x, msg.point.y, msg.point.z]}
    import numpy as np

    fields = [(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    cols = {}
    raw = np.asarray(msg.data, np.uint8).reshape(msg.width, msg.point_step) if msg.width else None
    for name, off, _, _ in fields:
        cols[name] = [] if raw is None else np.ascontiguousarray(raw[:, off:off + 4]).view("<f4").ravel().tolist()
    return {"frame_id": msg.header.frame_id, "sec": msg.header.stamp.sec, "nanosec": msg.header.stamp.nanosec,
            "width": msg.width, "height": msg.height, "point_step": msg.point_step, "fields": fields, **cols}


if __name__ == "__main__":
    main()
