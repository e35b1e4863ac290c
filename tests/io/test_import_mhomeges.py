"""``waveman import mhomeges`` on a small folder built from the committed fixtures (tests/fixtures/mhomeges)."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from waveman.cli import main
from waveman.io import dataset as dataset_mod
from waveman.io import mhomeges as mh
from waveman.io.dataset import open_dataset
from waveman.io.sources import open_source
from waveman.radar.config import RadarConfig
from waveman.runtime.segment import GestureSegmenter, SegmentConfig

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "mhomeges"
PUSH = FIX / "longGes_1.2m" / "806" / "point_806_1.2m_push.csv.gz"
DOWN = FIX / "longGes_3m" / "810" / "point_810_3m_down.csv.gz"
ROTATE = FIX / "longGes_2.4m" / "806" / "point_806_2.4m_rotate.csv.gz"

#: (copied fixture, path in the folder, participant, position, label, kind)
FILES = [
    (PUSH, "longGes_1.2m/806/point_806_1.2m_push.csv.gz", "U806", "1.2m", "push", "gesture"),
    (PUSH, "longGes_1.2m/804/point_804_1.2m_clap.csv.gz", "U804", "1.2m", "clap", "gesture"),
    (DOWN, "longGes_3m/810/point_810_3m_down.csv.gz", "U810", "3m", "down", "gesture"),
    (DOWN, "longGes_3m/804/point_804_3m_z.csv.gz", "U804", "3m", "z", "gesture"),
    (DOWN, "dailyRandom/point_804_tiny.csv.gz", "U804", "dailyRandom", "none", "reject"),
    (PUSH, "dailyRandom/point_826_tiny.csv.gz", "U826", "dailyRandom", "none", "reject"),
]
#: Misspelt names: skipped and counted.
MISSPELT = [(ROTATE, "longGes_2.4m/806/point_806_2.4m_rotate.csv.gz"),
            (PUSH, "longGes_1.2m/806/point_806_1.2m_circle].csv.gz")]


class _Read(BaseException):
    """Raised if a recording is read (no CLI error class catches it)."""


@pytest.fixture
def folder(tmp_path) -> Path:
    root = tmp_path / "mhomeges"
    for src, rel, *_ in FILES + MISSPELT:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, root / rel)
    (tmp_path / "out").mkdir()
    return root


def _run(argv, capsys):
    rc = main(["import", "mhomeges", *map(str, argv)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _expected_segments(src: Path, kind: str = "gesture") -> list[list[int]]:
    """Frame indices of the segments the reader keeps: the segments serve's segmenter gives the model
    (``--segment mhomeges``); of a gesture file only those overlapping exactly one of its repetitions
    (runs of frames between pauses) but the last."""
    with open_source(f"mhomeges:{src}", realtime=False) as s:
        seg = GestureSegmenter(SegmentConfig.preset("mhomeges"), s.frame_period_s)
        cut = [x for f, _ in s.frames_with_truth() for x in seg.push(f)] + seg.flush()
    served = [[f.frame_index for f in x.frames] for x in cut if x.reason != "too_long"]
    if kind != "gesture":
        return served
    reps = [(r[0].frame_index, r[-1].frame_index) for r in mh.split_repetitions(mh.read_recording(src))[:-1]]
    return [f for f in served if sum(a <= f[-1] and b >= f[0] for a, b in reps) == 1]


def test_rows_are_what_the_files_say(folder, capsys):
    out = folder.parent / "out" / "real.h5"
    rc, stdout, err = _run([folder, "--out", out], capsys)
    assert rc == 0, err
    # The two misspelt files: one warning line that counts them, nothing else on stderr.
    assert err.strip().splitlines() == [err.strip()] and "warning: " in err and "skipped 2 file(s)" in err
    ds = open_dataset(out)
    assert ds.radar_config == RadarConfig.preset("iwr1443").to_dict()
    assert ds.radar_config["frame_period_s"] == pytest.approx(mh.FRAME_PERIOD_S)
    meta = {k: np.asarray(v) for k, v in ds.meta.items()}
    n_total = 0
    for src, rel, participant, position, label, kind in FILES:
        rows = np.flatnonzero(meta["source"] == Path(rel).name)
        expected = _expected_segments(src, kind)
        assert len(rows) == len(expected) >= 1, rel
        if kind == "gesture":
            assert len(rows) == 2, rel  # three segments per fixture, the last left out
        n_total += len(rows)
        for i, seg in zip(rows, expected):
            assert (meta["participant"][i], meta["position"][i], meta["label"][i], meta["kind"][i]) == \
                (participant, position, label, kind), rel
            s = ds[int(i)]
            assert [f.frame_index for f in s.frames] == seg
            t = np.array([f.timestamp for f in s.frames])
            # Frame times kept: the recording's frame counter times its 100 ms period, no gap inside.
            np.testing.assert_allclose(t, np.array(seg) * mh.FRAME_PERIOD_S, atol=1e-9)
            np.testing.assert_allclose(np.diff(t), mh.FRAME_PERIOD_S, atol=1e-9)
        if kind == "gesture":
            assert np.all(meta["distance_m"][rows] == float(position.removesuffix("m")))
            assert np.all(meta["gesture"][rows] == label)
        else:
            assert np.all(np.isnan(meta["distance_m"][rows])) and np.all(meta["gesture"][rows] == "dailyRandom")
    n_reject = int((meta["kind"] == "reject").sum())
    assert len(ds) == n_total == 8 + n_reject and n_reject >= 2
    assert sorted(set(meta["label"][meta["kind"] == "reject"])) == ["none"]
    assert f"8 gesture and {n_reject} reject samples of 4 participants at 3 positions" in stdout
    assert ds.attrs["cut"].startswith("runtime segmenter")


def test_selection_options(folder, capsys):
    out = folder.parent / "out" / "sel.h5"
    rc, _, err = _run([folder, "--out", out, "--distances", "3m", "--users", "U804"], capsys)
    assert rc == 0, err
    m = open_dataset(out).meta
    # U804 at 3 m, and U804's daily motion (the distances do not select the daily files).
    assert sorted(set(zip(m["source"], m["kind"]))) == [("point_804_3m_z.csv.gz", "gesture"),
                                                        ("point_804_tiny.csv.gz", "reject")]
    rc, _, err = _run([folder, "--out", out, "--force", "--distances", "1.2,3", "--no-reject"], capsys)
    assert rc == 0, err
    m = open_dataset(out).meta
    assert set(m["kind"]) == {"gesture"} and set(m["position"]) == {"1.2m", "3m"} and len(m["kind"]) == 8
    rc, _, err = _run([folder, "--out", out, "--force", "--users", "826"], capsys)
    assert rc == 0, err
    m = open_dataset(out).meta
    daily = PUSH  # the fixture copied as U826's daily motion
    assert set(m["participant"]) == {"U826"} and set(m["kind"]) == {"reject"}
    assert len(m["kind"]) == len(_expected_segments(daily, "reject"))


def test_interrupted_import_leaves_no_file_and_keeps_the_old_one(folder, capsys, monkeypatch):
    out_dir = folder.parent / "out"
    out = out_dir / "real.h5"

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(dataset_mod, "_write_meta", interrupted)  # part-way: points already written
    rc, _, err = _run([folder, "--out", out], capsys)
    assert rc == 130 and "interrupted" in err
    assert list(out_dir.iterdir()) == []  # neither FILE.h5 nor its temporary file
    out.write_bytes(b"an earlier dataset")
    rc, _, _ = _run([folder, "--out", out, "--force"], capsys)
    assert rc == 130
    assert list(out_dir.iterdir()) == [out] and out.read_bytes() == b"an earlier dataset"


@pytest.mark.parametrize("args, words", [
    (["@empty", "--out", "@out/x.h5"], ["no mHomeGes recordings"]),
    (["@DIR", "--out", "@out/x.h5", "--users", "U804,U999"], ["U999", "it has U804, U806, U810, U826"]),
    (["@DIR", "--out", "@out/x.h5", "--users", "U826", "--no-reject"], ["U826", "it has U804, U806, U810"]),
    (["@DIR", "--out", "@out/x.h5", "--users", "bob"], ["'bob'", "U804"]),
    (["@DIR", "--out", "@out/x.h5", "--distances", "1.2m,2.55m"], ["2.55m", "it has 1.2m, 3m"]),
    (["@DIR", "--out", "@out/x.h5", "--distances", "far"], ["--distances", "'far'"]),
    (["@DIR", "--out", "@missing/x.h5"], ["missing", "does not exist"]),
    (["@DIR", "--out", "@out"], ["is a folder"]),
    (["@DIR", "--out", "@out/old.h5"], ["exists", "--force"]),
    (["@missing", "--out", "@out/x.h5"], ["not a folder"]),
])
def test_bad_input_is_one_line_before_any_recording_is_read(folder, capsys, monkeypatch, args, words):
    (folder.parent / "empty").mkdir()
    (folder.parent / "out" / "old.h5").write_bytes(b"keep me")

    def no_reading(*a, **k):
        raise _Read("a recording was read before the input was checked")

    monkeypatch.setattr(mh, "read_recording", no_reading)
    argv = [a.replace("@DIR", str(folder)).replace("@", f"{folder.parent}/") for a in args]
    rc, _, err = _run(argv, capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("waveman import mhomeges: error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert sorted(p.name for p in (folder.parent / "out").iterdir()) == ["old.h5"]
    assert (folder.parent / "out" / "old.h5").read_bytes() == b"keep me"
