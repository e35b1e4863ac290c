"""The link states in the page's header: the radar source's own report (``source.link``) where it has
one, else the age of its last frame; the robot bridge's state polls."""

import enum
from types import SimpleNamespace

import pytest

from waveman.dashboard.links import radar_link, read_source_link
from waveman.dashboard.robot_link import RobotLink


class State(enum.Enum):
    UP = "up"
    DOWN = "down"


class MethodLink:
    def __init__(self):
        self.calls = 0

    def link(self):
        self.calls += 1
        return {"state": "down", "frames_lost": 4, "reconnects": 1, "last_error": "port vanished"}


@pytest.mark.parametrize("source, expected", [
    (SimpleNamespace(), None),  # no link at all (sim:, replay:, mhomeges:)
    (SimpleNamespace(link=None), None),
    (SimpleNamespace(link=SimpleNamespace(up=True, lost_frames=12, reconnects=2)),
     {"state": "up", "lost_frames": 12, "reconnects": 2, "error": None}),
    (SimpleNamespace(link={"state": "down", "lost_frames": 3, "error": "read timed out"}),
     {"state": "down", "lost_frames": 3, "reconnects": None, "error": "read timed out"}),
    (SimpleNamespace(link=SimpleNamespace(state=State.UP, lost=0)),
     {"state": "up", "lost_frames": 0, "reconnects": None, "error": None}),
    (SimpleNamespace(link=SimpleNamespace(state="connecting", lost_frames=0)),
     {"state": "connecting", "lost_frames": 0, "reconnects": None, "error": None}),
    (MethodLink(), {"state": "down", "lost_frames": 4, "reconnects": 1, "error": "port vanished"}),
    (SimpleNamespace(link={"state": "maybe"}), None),  # a shape this reader does not know: none
    (SimpleNamespace(link={"up": True, "lost_frames": float("nan")}),
     {"state": "up", "lost_frames": None, "reconnects": None, "error": None}),
])
def test_reads_the_shapes_a_source_may_report_its_link_in(source, expected):
    assert read_source_link(source) == expected


def test_reads_the_ti_boards_link_state():
    ti_board = pytest.importorskip("waveman.io.ti_board")
    link = ti_board.LinkState("/dev/ttyUSB1")
    src = SimpleNamespace(link=link)
    assert radar_link(src, 0, None, False, None, 0.05)["state"] == "connecting"
    for n in (10, 11, 15):  # frames 12-14 never arrived
        link.frame(n)
    st = radar_link(src, 3, 0.01, False, None, 0.05)
    assert (st["state"], st["lost_frames"], st["reconnects"], st["reported"]) == ("up", 3, 0, True)
    link.down("device reports readiness to read but returned no data")
    st = radar_link(src, 3, 0.2, False, None, 0.05)
    assert (st["state"], st["detail"]) == ("down", "device reports readiness to read but returned no data")


def test_a_source_without_a_link_is_up_while_frames_arrive():
    src = SimpleNamespace()
    assert radar_link(src, 0, None, False, None, 0.05)["state"] == "waiting"
    up = radar_link(src, 120, 0.04, False, None, 0.05)
    assert up["state"] == "up" and not up["reported"] and up["lost_frames"] is None and up["frames"] == 120
    # down after 10 frame periods without a frame, but never sooner than 1 s
    assert radar_link(src, 120, 0.95, False, None, 0.05)["state"] == "up"
    down = radar_link(src, 120, 1.2, False, None, 0.05)
    assert down["state"] == "down" and down["detail"] == "no frame for 1.2 s"
    assert radar_link(src, 120, 1.9, False, None, 0.2)["state"] == "up"  # 10 x 0.2 s = 2 s
    assert radar_link(src, 120, 2.1, False, None, 0.2)["state"] == "down"


def test_the_sources_own_report_wins_while_the_stream_runs():
    link = SimpleNamespace(up=True, lost_frames=0, reconnects=0)
    src = SimpleNamespace(link=link)
    assert radar_link(src, 50, 0.02, False, None, 0.05)["state"] == "up"
    link.up, link.lost_frames, link.error = False, 7, "serial port closed"
    down = radar_link(src, 50, 0.02, False, None, 0.05)  # a frame just arrived, but the source says down
    assert (down["state"], down["lost_frames"], down["detail"], down["reported"]) == \
        ("down", 7, "serial port closed", True)


def test_an_ended_or_failed_stream():
    src = SimpleNamespace(link=SimpleNamespace(up=True, lost_frames=2))
    ended = radar_link(src, 10, 0.1, True, None, 0.05)
    assert ended["state"] == "ended" and ended["lost_frames"] == 2
    failed = radar_link(SimpleNamespace(), 10, 3.0, True, "OSError: unplugged", 0.05)
    assert failed["state"] == "down" and failed["detail"] == "OSError: unplugged"


def test_a_link_report_that_raises_counts_as_none_and_says_so():
    class Broken:
        @property
        def link(self):
            raise RuntimeError("lock held")

    st = radar_link(Broken(), 10, 0.02, False, None, 0.05)
    assert st["state"] == "up" and not st["reported"]
    assert st["detail"] == "link report unreadable: RuntimeError: lock held"


def test_robot_link_is_up_while_the_last_poll_answered_recently():
    now = [100.0]
    link = RobotLink(stale_s=1.0, clock=lambda: now[0])
    assert link.status() == {"state": "down", "age_s": None, "error": None, "polls": 0, "failures": 0}
    link.polled()
    now[0] = 100.4
    st = link.status()
    assert st["state"] == "up" and st["age_s"] == pytest.approx(0.4)
    now[0] = 101.5  # no poll answered for 1.5 s (a poll hanging on its timeout)
    assert link.status()["state"] == "down"
    link.polled("ConnectionRefusedError: [Errno 111] Connection refused")
    st = link.status()
    assert st["state"] == "down" and st["age_s"] == pytest.approx(1.5) and "refused" in st["error"]
    assert (st["polls"], st["failures"]) == (2, 1)
    link.polled()
    assert link.status()["state"] == "up" and link.status()["error"] is None
