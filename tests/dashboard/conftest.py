"""Fixtures shared by the dashboard tests."""

import pytest

from waveman.io.dataset import Sample, write_dataset

from .standins import ScriptedSource


@pytest.fixture
def replay(tmp_path):
    """Six recorded 1 s gestures of a person at 2.5 m, +10 deg (the replay: source adds quiet between)."""
    frames = list(ScriptedSource(events=[(0.2, 1.0)], distance_m=2.5, azimuth_deg=10.0, realtime=False,
                                 stop_after_s=1.5))
    path = tmp_path / "rec.h5"
    write_dataset(path, [Sample(frames, {"gesture": "wave"}) for _ in range(6)], radar_config={"frame_period_s": 0.05})
    return path
