"""A recorded instance seen from farther away: the radar equation's SNR loss and the detector's threshold."""

from pathlib import Path

import numpy as np
import pytest

from waveman.features.attenuate import attenuate, loss_db
from waveman.io import mhomeges as mh
from waveman.radar.pointcloud import PointCloud

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "mhomeges"


def _frame(i, snr):
    snr = np.asarray(snr, float)
    n = len(snr)
    return PointCloud.from_xyz(np.zeros(n), np.full(n, 1.5), np.zeros(n), np.full(n, 0.5), np.full(n, 2.0), snr,
                               frame_index=i, timestamp=0.1 * i)


def test_the_loss_grows_with_the_fourth_power_of_range():
    assert loss_db(1.5, 3.0) == pytest.approx(40 * np.log10(2.0))  # 12.04 dB for twice the range
    assert loss_db(1.2, 3.0) == pytest.approx(15.92, abs=0.01)
    assert loss_db(2.0, 2.0) == 0.0
    with pytest.raises(ValueError, match="ranges"):
        loss_db(0.0, 3.0)


def test_the_dim_points_go_under_the_threshold_and_the_dim_ends_are_cut():
    frames = [_frame(0, [3.0, 4.0]), _frame(1, [3.0, 12.0, 20.0]), _frame(2, [5.0]), _frame(3, [15.0]),
              _frame(4, [3.0, 8.0])]
    far = attenuate(frames, 6.0)  # the threshold: 3 dB, the lowest SNR recorded
    assert [f.frame_index for f in far] == [1, 2, 3]  # frames 0 and 4 hold nothing above 9 dB: cut
    np.testing.assert_allclose(far[0].snr, [6.0, 14.0])
    assert len(far[1]) == 0  # an empty frame inside the instance stays
    np.testing.assert_allclose(far[2].snr, [9.0])
    np.testing.assert_allclose(far[0].amplitude, 2.0 * 10 ** (-6.0 / 20))  # a voltage: half the dB
    assert far[2].timestamp == pytest.approx(0.3) and far[0].y[0] == pytest.approx(1.5)
    assert attenuate(frames, 40.0) == []  # nothing is left
    same = attenuate(frames, 0.0)
    assert [len(f) for f in same] == [len(f) for f in frames]
    # a threshold of 0 dB keeps what was recorded at 6 dB or more
    assert [len(f) for f in attenuate(frames, 6.0, floor_db=0.0)] == [2, 0, 1, 1]


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_a_nearer_or_undefined_view_is_rejected(bad):
    with pytest.raises(ValueError, match="loss"):
        attenuate([_frame(0, [3.0])], bad)


def test_a_near_recording_seen_at_3_m_is_sparser_and_shorter():
    """The fixture's 1.2 m push of U806, as if at 3 m: fewer points in every repetition, never more
    frames, and every point left at or above the threshold the recording had."""
    path = FIX / "longGes_1.2m" / "806" / "point_806_1.2m_push.csv.gz"
    reps = mh.split_repetitions(mh.read_recording(path))
    assert len(reps) >= 2
    loss = loss_db(1.2, 3.0)
    for frames in reps:
        floor = min(float(f.snr.min()) for f in frames if len(f))
        far = attenuate(frames, loss)
        assert 0 < sum(len(f) for f in far) < 0.5 * sum(len(f) for f in frames)
        assert len(far) <= len(frames)
        assert min(float(f.snr.min()) for f in far if len(f)) >= floor - 1e-3
