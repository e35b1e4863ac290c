"""The dashboard on every file-backed source kind: frames flow and segments become decisions."""

import json
import time
import urllib.request

import pytest

from waveman.dashboard.live import FeatureView
from waveman.dashboard.server import Dashboard
from waveman.io.dataset import Sample, write_dataset
from waveman.io.sources import open_source
from waveman.runtime.segment import load_segment_config as segment_config
from waveman.runtime.segment import GestureSegmenter
from waveman.runtime.serve import Recogniser

from .harness import running
from .standins import FixedPipeline, ScriptedSource

SIM = """\
seed = 2
duration_s = 6.0
[radar]
preset = "mercury60"
[[events]]
at_s = 1.0
position = "P1"
participant = "S1"
gesture = "push"
"""


def mhomeges_csv(path, frames):
    """Frames written in the mHomeGes CSV layout (Frame #,# Obj,X,Y,Z,Doppler,Intensity)."""
    rows = ["Frame #,# Obj,X,Y,Z,Doppler,Intensity"]
    for f in frames:
        for k in range(len(f)):
            rows.append(f"{f.frame_index},{len(f)},{f.x[k]:.4f},{f.y[k]:.4f},{f.z[k]:.4f},{f.velocity[k]:.4f},300")
    path.write_text("\n".join(rows) + "\n")


def make_spec(kind, tmp_path):
    if kind == "sim":
        (tmp_path / "s.toml").write_text(SIM)
        return f"sim:{tmp_path / 's.toml'}", "default"
    gesture = list(ScriptedSource(events=[(0.5, 1.2)], distance_m=2.0, realtime=False, stop_after_s=2.5,
                                  frame_period_s=0.1 if kind == "mhomeges" else 0.05))
    if kind == "replay":
        write_dataset(tmp_path / "r.h5", [Sample(gesture, {"gesture": "wave"})] * 2, radar_config={"frame_period_s": 0.05})
        return f"replay:{tmp_path / 'r.h5'}", "default"
    path = tmp_path / "point_1_2m_push.csv"
    mhomeges_csv(path, [f for f in gesture if len(f)])
    return f"mhomeges:{path}", "mhomeges"


@pytest.mark.parametrize("kind", ["sim", "replay", "mhomeges"])
def test_every_source_kind_reaches_the_page_messages(kind, tmp_path):
    spec, preset = make_spec(kind, tmp_path)
    source = open_source(spec, realtime=False, seed=0)
    period, seg = source.frame_period_s, segment_config(preset)
    pipeline = FixedPipeline("push", 0.9)
    dash = Dashboard(lambda: source, lambda: GestureSegmenter(seg, period),
                     lambda: Recogniser(pipeline, period, seg), features=FeatureView.for_pipeline(None),
                     record_dir=tmp_path)
    with running(dash) as (base, dash, errors):
        deadline = time.monotonic() + 20
        while not dash.source_ended and time.monotonic() < deadline:
            time.sleep(0.05)
        with urllib.request.urlopen(f"http://{base}/api/status", timeout=5) as r:
            st = json.loads(r.read())
        assert st["source_ended"] and st["source_error"] is None, st
        assert st["frames"] >= 20 and st["decisions"] >= 1, st
        d = json.loads(dash.hub.latest["decision"])
        assert d["label"] == "push" and d["spec"]["raw"]["shape"][0] == 3
        assert not errors.records, errors.messages()


@pytest.mark.parametrize("kind, radar, period_s", [("sim", "mercury60", 0.05), ("replay", None, 0.05),
                                                    ("mhomeges", "iwr1443", 0.1)])
def test_recordings_name_the_radar_of_their_source(kind, radar, period_s, tmp_path):
    from waveman.dashboard.cli import source_radar

    spec, _ = make_spec(kind, tmp_path)
    drawn, stored, height_m = source_radar(spec, open_source(spec, realtime=False))
    assert stored.get("name") == radar  # the replayed file's own (nameless) radar_config is kept as it is
    assert drawn.frame_period_s == pytest.approx(period_s)
    assert (height_m is not None) == (kind == "sim")
