"""``serve --ros2`` to a subscriber in another process over loopback DDS; the ROS 2 type layout."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.ros2.loopback import dds_domain  # noqa: F401 (fixture)
from tests.ros2.standin import serve_printing, tiny_dataset
from waveman.ros2 import messages as m
from waveman.ros2.dds import check_domain_id

pytest.importorskip("cyclonedds")
pytest.importorskip("rosbags")
SUBSCRIBER = Path(__file__).with_name("subscriber.py")


def test_points_and_gestures_reach_a_ros2_subscriber_in_another_process(tmp_path, monkeypatch, capsys, dds_domain):
    from waveman.io.sources import open_source

    data = tiny_dataset(tmp_path / "r.h5")
    out = tmp_path / "got.json"
    sub = subprocess.Popen([sys.executable, str(SUBSCRIBER), str(dds_domain), "3", "20", str(out)],
                           stdout=subprocess.PIPE, text=True)
    try:
        assert sub.stdout.readline().strip() == "ready"
        rc, printed, err = serve_printing(monkeypatch, capsys, ["--source", f"replay:{data}", "--ros2", "--ros2-domain",
                                                        str(dds_domain), "--ros2-wait-s", "10"])
        sub.wait(timeout=30)
    finally:
        if sub.poll() is None:
            sub.kill()
    assert rc == 0 and sub.returncode == 0
    got = json.loads(out.read_text())
    # gestures: each sent decision, the very JSON serve --print printed; segments: every decision
    sent = [d for d in printed if d["sent"]]
    assert [d["label"] for d in sent] == ["push", "wave", "swipe_right"]
    assert [json.loads(g) for g in got[m.GESTURE]] == sent
    assert [json.loads(g) for g in got[m.SEGMENT]] == printed
    assert [u["xyz"] for u in got[m.USER]] == [[d["user"]["x"], d["user"]["y"], d["user"]["z"]] for d in sent]
    assert {u["frame_id"] for u in got[m.USER]} == {"waveman_radar"}
    # points: every frame of the source, field for field (best effort, yet nothing is lost on loopback)
    with open_source(f"replay:{data}", realtime=False) as src:
        frames = [f for f, _ in src.frames_with_truth()]
    clouds = got[m.POINTS]
    assert len(clouds) == len(frames)
    for cloud, frame in zip(clouds, frames):
        assert cloud["frame_id"] == "waveman_radar" and cloud["height"] == 1 and cloud["width"] == len(frame)
        assert (cloud["sec"], cloud["nanosec"]) == m.stamp(frame.timestamp)
        assert [f[0] for f in cloud["fields"]] == list(m.POINT_FIELDS)
        assert {f[2] for f in cloud["fields"]} == {7} and cloud["point_step"] == 24  # FLOAT32 x 6
        for name in ("x", "y", "z", "velocity", "snr", "amplitude"):
            np.testing.assert_array_equal(np.float32(cloud[name]), getattr(frame, name))


def test_idl_bytes_equal_ros2_cdr_from_rosbags():
    """Our DDS samples are byte for byte what ROS 2's CDR (rosbags' serialiser) makes of the same message."""
    from rosbags.typesys import Stores, get_typestore

    from waveman.radar.pointcloud import PointCloud
    from waveman.ros2 import idl

    ts = get_typestore(Stores.ROS2_HUMBLE)
    t = ts.types
    frame = PointCloud.from_xyz([0.1, -0.2], [1.5, 2.0], [0.0, 0.3], [0.5, -0.5], [1.0, 2.0], snr=[9.0, 12.0],
                                timestamp=12.345678901)
    c = m.cloud_fields(frame)
    ours = idl.PointCloud2_(idl.Header_(idl.Time_(c.sec, c.nanosec), m.FRAME_ID), 1, c.width,
                            [idl.PointField_(*f) for f in c.point_fields], False, 24, 24 * c.width, c.data, True)
    theirs = t["sensor_msgs/msg/PointCloud2"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=c.sec, nanosec=c.nanosec),
                                        frame_id=m.FRAME_ID),
        height=1, width=c.width, is_bigendian=False, point_step=24, row_step=24 * c.width, is_dense=True,
        fields=[t["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=d, count=k) for n, o, d, k in c.point_fields],
        data=np.frombuffer(c.data, np.uint8))
    assert ours.serialize() == bytes(ts.serialize_cdr(theirs, "sensor_msgs/msg/PointCloud2"))
    assert ours.serialize()[:4] == b"\x00\x01\x00\x00"  # CDR little-endian (XCDR1), as ROS 2
    assert (c.sec, c.nanosec) == (12, 345678901)
    ps = idl.PointStamped_(idl.Header_(idl.Time_(3, 4), "waveman_radar"), idl.Point_(0.5, 2.0, -0.25))
    ref = t["geometry_msgs/msg/PointStamped"](header=t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=3, nanosec=4), frame_id="waveman_radar"),
        point=t["geometry_msgs/msg/Point"](x=0.5, y=2.0, z=-0.25))
    assert ps.serialize() == bytes(ts.serialize_cdr(ref, "geometry_msgs/msg/PointStamped"))
    assert idl.String_("{}").serialize() == bytes(ts.serialize_cdr(t["std_msgs/msg/String"](data="{}"),
                                                                   "std_msgs/msg/String"))


def test_domain_id_out_of_range_is_a_one_line_error(monkeypatch, capsys, tmp_path):
    assert check_domain_id(0) == 0 and check_domain_id(232) == 232
    for bad in (-1, 233, "x", 1.5):
        with pytest.raises(ValueError):
            check_domain_id(bad)
    data = tiny_dataset(tmp_path / "r.h5")
    rc, _, err = serve_printing(monkeypatch, capsys, ["--source", f"replay:{data}", "--ros2", "--ros2-domain", "233"])
    assert rc == 2 and "waveman serve: error: --ros2-domain 233: out of range" in err and "Traceback" not in err
    monkeypatch.setenv("ROS_DOMAIN_ID", "400")
    rc, _, err = serve_printing(monkeypatch, capsys, ["--source", f"replay:{data}", "--ros2"])
    assert rc == 2 and "ROS_DOMAIN_ID 400: out of range" in err
