"""The serve loop's ROS 2 outputs together: the DDS publisher and/or the MCAP recorder, called
per frame and per decision."""

from __future__ import annotations

import json
import sys
from typing import Any


class Outputs:
    """Fans :meth:`frame` and :meth:`decision` out to each of ``sinks`` (publisher, recorder)."""

    def __init__(self, sinks: list[Any]):
        self.sinks = list(sinks)

    def frame(self, frame, truth=None) -> None:
        for s in self.sinks:
            s.frame(frame, truth)

    def decision(self, decision) -> None:
        for s in self.sinks:
            s.decision(decision)

    def close(self) -> None:
        for s in self.sinks:
            s.close()
            if hasattr(s, "summary"):
                print(json.dumps(s.summary()), file=sys.stderr)


def open_outputs(*, ros2_domain: int | None = None, record: str | None = None, frame_period_s: float = 0.05,
                 source: str = "", wait_s: float = 0.0) -> Outputs | None:
    """The outputs ``serve`` was asked for, or None.

    Parameters
    ----------
    ros2_domain
        Publish on this ROS 2 domain (None: no DDS).
    record
        Write an MCAP file here (None: no recording).
    frame_period_s, source
        Kept in the recording's metadata.
    wait_s
        Wait up to this long for a subscriber on every topic before the first frame.
    """
    sinks: list[Any] = []
    try:
        if record is not None:
            from .record import McapRecorder

            sinks.append(McapRecorder(record, frame_period_s, source))
        if ros2_domain is not None:
            from .publisher import Ros2Publisher

            pub = Ros2Publisher(ros2_domain)
            sinks.append(pub)
            if wait_s > 0 and not pub.wait_for_subscribers(wait_s):
                print(json.dumps({"event": "ros2", "warning": f"no subscriber on every topic after {wait_s:g} s"}),
                      file=sys.stderr)
    except BaseException:
        for s in sinks:
            s.close()
        raise
    return Outputs(sinks) if sinks else None
