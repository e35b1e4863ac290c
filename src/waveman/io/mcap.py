"""``mcap:FILE.mcap``: replay a recording made by ``serve --record`` (or any ROS 2 MCAP with a
``/waveman/points`` PointCloud2 topic) frame for frame, with its ground truth when it has one.

Frames come from ``/waveman/points`` in file order, timed by their header stamps; the ground
truth from ``/waveman/truth`` (matched by stamp). Every other topic is skipped; what was
skipped is said once on stderr (the decisions WaveMan recorded are outputs, not inputs).
Messages are decoded with rosbags' CDR deserialiser against the ROS 2 type store.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any, Iterator

from ..radar.pointcloud import PointCloud
from ..ros2 import messages as m
from ..ros2.record import typestore

#: Topics that are WaveMan's own outputs: known, not replayed, not reported as unknown.
OUTPUT_TOPICS = (m.GESTURE, m.USER, m.SEGMENT)
DEFAULT_FRAME_PERIOD_S = 0.05
INSTALL_HINT = "mcap: sources need mcap and rosbags: pip install 'waveman[ros2]'"


def _reader(fh, spec: str):
    try:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
    except ImportError as exc:
        raise ValueError(f"{INSTALL_HINT} ({exc})") from None
    try:
        reader = make_reader(fh)
        summary = reader.get_summary()
    except (McapError, ValueError, EOFError, OSError) as exc:
        raise ValueError(f"source {spec}: not a readable MCAP file ({type(exc).__name__}: {exc})") from None
    return reader, summary, McapError


def _frame_period(reader, stamps: list[int]) -> float:
    for md in reader.iter_metadata():
        if md.name == "waveman" and "frame_period_s" in md.metadata:
            try:
                period = float(md.metadata["frame_period_s"])
            except ValueError:
                break
            if period > 0:
                return period
    diffs = sorted(b - a for a, b in zip(stamps, stamps[1:]) if b > a)
    return diffs[len(diffs) // 2] * 1e-9 if diffs else DEFAULT_FRAME_PERIOD_S


def _skipped(summary) -> dict[str, int]:
    """Message counts of the topics this replay does not read (from the file's statistics)."""
    counts = getattr(getattr(summary, "statistics", None), "channel_message_counts", None) or {}
    out: Counter = Counter()
    for cid, channel in (summary.channels if summary else {}).items():
        if channel.topic not in (m.POINTS, m.TRUTH) + OUTPUT_TOPICS:
            out[channel.topic] += int(counts.get(cid, 0))
    return dict(out)


def read_mcap(spec: str, path: Path, *, log=None):
    """(frames, frame period in s) of an MCAP recording (see the module docstring): ``frames()``
    yields (PointCloud, ground truth or None) in recorded order, what
    :class:`waveman.io.sources.FrameSource` replays. ``log`` (stderr by default) gets one JSON line
    naming the skipped topics, and one at the end counting the messages that could not be decoded."""
    log = log if log is not None else sys.stderr
    ts = typestore()
    with path.open("rb") as fh:
        reader, summary, mcap_error = _reader(fh, spec)
        channels = summary.channels if summary else {}
        points = [cid for cid, c in channels.items() if c.topic == m.POINTS]
        if not points:
            topics = sorted({c.topic for c in channels.values()})
            raise ValueError(f"source {spec}: no {m.POINTS} topic (topics: {', '.join(topics) or 'none'})")
        truths: dict[int, Any] = {}
        stamps: list[int] = []
        bad: Counter = Counter()
        try:
            for schema, channel, message in reader.iter_messages(topics=[m.POINTS, m.TRUTH], log_time_order=False):
                if channel.topic == m.TRUTH:
                    try:
                        item = json.loads(ts.deserialize_cdr(message.data, "std_msgs/msg/String").data)
                        truths[int(item["stamp_ns"])] = item["truth"]
                    except Exception:  # noqa: BLE001 (any decoding failure is the same rejection)
                        bad[m.TRUTH] += 1
                else:
                    stamps.append(message.log_time)
        except mcap_error as exc:
            raise ValueError(f"source {spec}: damaged MCAP file ({exc})") from None
        period = _frame_period(reader, stamps)
    skipped = _skipped(summary)
    if skipped:
        log.write(json.dumps({"event": "mcap_skipped", "source": spec, "topics": skipped}) + "\n")

    def frames() -> Iterator[tuple[PointCloud, Any]]:
        k = 0
        with path.open("rb") as fh:
            reader, _, _ = _reader(fh, spec)
            for schema, channel, message in reader.iter_messages(topics=[m.POINTS], log_time_order=False):
                try:
                    frame, stamp_ns = _decode_cloud(ts, schema, channel, message.data, k)
                except Exception as exc:  # noqa: BLE001 (a malformed message is counted, not fatal)
                    bad[m.POINTS] += 1
                    if bad[m.POINTS] == 1:
                        log.write(json.dumps({"event": "mcap_malformed", "source": spec, "topic": m.POINTS,
                                              "detail": f"{type(exc).__name__}: {exc}"[:200]}) + "\n")
                    continue
                yield frame, (dict(truths[stamp_ns]) if stamp_ns in truths else None)
                k += 1
        if bad:
            log.write(json.dumps({"event": "mcap_dropped", "source": spec, "messages": dict(bad)}) + "\n")

    return frames, period


def _decode_cloud(ts, schema, channel, data: bytes, k: int) -> tuple[PointCloud, int]:
    if channel.message_encoding != "cdr" or schema is None or schema.name != m.TOPIC_TYPES[m.POINTS]:
        raise ValueError(f"{channel.topic}: expected {m.TOPIC_TYPES[m.POINTS]} in cdr, got "
                         f"{getattr(schema, 'name', None)} in {channel.message_encoding}")
    msg = ts.deserialize_cdr(data, m.TOPIC_TYPES[m.POINTS])
    stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    f = msg.fields
    frame = m.frame_from_cloud([x.name for x in f], [int(x.offset) for x in f], [int(x.datatype) for x in f],
                               int(msg.point_step), int(msg.width), int(msg.height), bytes(msg.data),
                               bool(msg.is_bigendian), stamp_ns * 1e-9, k)
    return frame, stamp_ns
