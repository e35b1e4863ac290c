"""The mHomeGes reader on three truncated public recordings (tests/fixtures/mhomeges)."""

import gzip
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from waveman.io import mhomeges as mh
from waveman.io.dataset import open_dataset
from waveman.radar.pointcloud import PointCloud

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "mhomeges"
PUSH = FIX / "longGes_1.2m" / "806" / "point_806_1.2m_push.csv.gz"
DOWN = FIX / "longGes_3m" / "810" / "point_810_3m_down.csv.gz"


def _rows(path):
    with gzip.open(path, "rt") as fh:
        next(fh)
        return np.array([[float(v) for v in line.split(",")] for line in fh])


def test_read_recording_keeps_every_plausible_point_and_derives_geometry():
    raw = _rows(PUSH)
    frames = mh.read_recording(PUSH)
    # This file holds no corrupt row: every non-ghost row comes back, grouped by frame number.
    expected = raw[raw[:, 3] > 0]
    assert sum(len(f) for f in frames) == len(expected)
    assert [f.frame_index for f in frames] == sorted(set(expected[:, 0].astype(int)))
    f = frames[0]
    first = expected[expected[:, 0] == f.frame_index]
    np.testing.assert_allclose(f.x, first[:, 2], rtol=1e-6)
    np.testing.assert_allclose(f.velocity, first[:, 5], rtol=1e-6)
    np.testing.assert_allclose(f.range, np.linalg.norm(first[:, 2:5], axis=1), rtol=1e-5)
    np.testing.assert_allclose(f.azimuth, np.arctan2(first[:, 2], first[:, 3]), atol=1e-6)
    assert f.timestamp == pytest.approx(f.frame_index * 0.1)
    # The person stands 1.2 m in front of the radar: the median point is there.
    y = np.concatenate([fr.y for fr in frames])
    assert 1.0 < np.median(y) < 1.4


def test_corrupt_burst_is_dropped_and_no_impossible_value_survives():
    raw = _rows(DOWN)
    bad = ~mh.valid_rows(raw)
    assert bad.sum() > 10 and set(raw[bad, 0].astype(int)) == {883}
    frames = mh.read_recording(DOWN)
    assert 883 not in [f.frame_index for f in frames]
    pts = np.concatenate([f.to_array() for f in frames])
    assert np.all(np.abs(pts[:, 3]) <= 5.5) and np.all(pts[:, 1] > 0) and np.all(pts[:, 4] < 60000)
    assert 882 in [f.frame_index for f in frames] and 884 in [f.frame_index for f in frames]


def test_split_repetitions_on_gaps_fills_short_gaps_with_empty_frames():
    reps = mh.split_repetitions(mh.read_recording(PUSH))
    assert [(r[0].frame_index, r[-1].frame_index) for r in reps] == [(120, 127), (166, 178), (219, 232)]
    for r in reps:  # contiguous time axis inside an instance
        assert [f.frame_index for f in r] == list(range(r[0].frame_index, r[-1].frame_index + 1))
    # The same count for any threshold between the short in-gesture gaps and the pauses.
    assert {len(mh.split_repetitions(mh.read_recording(PUSH), gap_frames=g)) for g in range(6, 13)} == {3}
    down = mh.split_repetitions(mh.read_recording(DOWN))
    assert len(down) == 3


def test_split_repetitions_drops_short_segments_and_rejects_bad_arguments():
    f = [PointCloud.from_xyz([0], [1], [0], [0], [1], frame_index=i) for i in (0, 1, 2, 30, 31, 32, 33, 34)]
    reps = mh.split_repetitions(f, gap_frames=10, min_frames=5)
    assert len(reps) == 1 and reps[0][0].frame_index == 30
    with pytest.raises(ValueError, match="gap_frames"):
        mh.split_repetitions(f, gap_frames=0)
    with pytest.raises(ValueError, match="out of order"):
        mh.split_repetitions(f[::-1])


def test_scan_skips_and_counts_misnamed_files(tmp_path):
    shutil.copytree(FIX, tmp_path / "m")
    (tmp_path / "m" / "longGes_1.2m" / "806" / "point_806_1.2m_.csv.gz").write_bytes(PUSH.read_bytes())
    with pytest.warns(UserWarning, match="skipped 2 file"):
        recs = mh.scan(tmp_path / "m")
    assert [(r.user, r.distance_m, r.gesture) for r in recs] == [("806", 1.2, "push"), ("810", 3.0, "down")]


def test_plain_csv_reads_like_gzip(tmp_path):
    plain = tmp_path / "point_806_1.2m_push.csv"
    with gzip.open(PUSH, "rb") as src:
        plain.write_bytes(src.read())
    a, b = mh.read_recording(PUSH), mh.read_recording(plain)
    assert len(a) == len(b) and all(np.array_equal(x.to_array(), y.to_array()) for x, y in zip(a, b))


def test_bad_files_get_clear_errors(tmp_path):
    with pytest.raises(mh.MHomeGesError, match="no such file"):
        mh.read_recording(tmp_path / "missing.csv.gz")
    bad = tmp_path / "x.csv"
    bad.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(mh.MHomeGesError, match="header"):
        mh.read_recording(bad)
    trunc = tmp_path / "t.csv.gz"
    trunc.write_bytes(PUSH.read_bytes()[:500])
    with pytest.raises(mh.MHomeGesError, match="unreadable"):
        mh.read_recording(trunc)
    with pytest.raises(mh.MHomeGesError, match="not a folder"):
        mh.scan(tmp_path / "nope")
    with pytest.raises(ValueError, match="gestures"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mh.load_samples(FIX, gestures=["wave"])


def test_recordings_of_one_segment_each_are_an_error_that_names_the_last_segment_rule(tmp_path):
    f = tmp_path / "longGes_1.2m" / "806" / "point_806_1.2m_push.csv.gz"
    f.parent.mkdir(parents=True)
    rows = ["Frame #,# Obj,X,Y,Z,Doppler,Intensity"] + [f"{i},1,0.1,1.2,0.0,0.5,20" for i in range(100, 110)]
    f.write_bytes(gzip.compress(("\n".join(rows) + "\n").encode()))
    with pytest.raises(mh.MHomeGesError, match="no gesture instance.*last segment.*drop_trailing=False keeps it"):
        mh.load_samples(tmp_path, progress=False)
    assert len(mh.load_samples(tmp_path, drop_trailing=False, progress=False)) == 1


def test_loader_gives_dataset_samples_and_converts_to_hdf5(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        samples = mh.load_samples(FIX, distances=[3.0], progress=False)
        every = mh.load_samples(FIX, distances=[3.0], drop_trailing=False, progress=False)
        # The last segment of a file (the volunteer stopping the recording) is left out; the fixture
        # files are cut after three repetitions, so here it is a real one.
        assert len(every) == 3 and len(samples) == 2
        for a, b in zip(samples, every):
            assert [f.frame_index for f in a.frames] == [f.frame_index for f in b.frames]
        assert [s.meta["repetition"] for s in samples] == [0, 1]
        m = samples[0].meta
        assert (m["participant"], m["label"], m["position"], m["distance_m"], m["kind"]) == ("U810", "down", "3m", 3.0, "gesture")
        out = mh.convert(FIX, tmp_path / "m.h5", progress=False)
    ds = open_dataset(out)
    assert len(ds) == 4 and sorted(set(ds.meta["label"])) == ["down", "push"]
    assert ds.radar_config["name"] == "iwr1443"
    s = ds[ds.select(position="3m")[0]]
    assert [f.frame_index for f in s.frames] == [f.frame_index for f in samples[0].frames]
