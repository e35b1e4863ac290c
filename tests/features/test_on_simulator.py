"""The issue's claims on the simulator's own samples (fast fidelity, a few per position)."""

import numpy as np
import pytest

from waveman.features.align import AlignConfig, align
from waveman.features.report import lateral_travel, metrics_of, nearest_centroid_accuracy, position_correlation
from waveman.features.spectrogram import FeatureConfig, spectrograms
from waveman.labels import GESTURES
from waveman.scene import scenario, simulate


@pytest.fixture(scope="module")
def table():
    cfg = AlignConfig()
    raw_cfg = FeatureConfig.preset("raw")
    al_cfg = FeatureConfig.preset("aligned", cfg.reference_distance_m)
    rows = []
    for name, dist, az, posture in scenario.PAPER_POSITIONS:
        for g in GESTURES:
            for rep in range(2):
                s = simulate.simulate_sample(g, position=name, distance_m=dist, azimuth_deg=az, posture=posture,
                                             participant="S1", repetition=rep, seed=100 * rep + len(rows))
                out = align(s.frames, cfg, "paper")
                rows.append((g, name, spectrograms(align(s.frames, cfg, "none"), raw_cfg), spectrograms(out, al_cfg),
                             out, s.meta))
    g = np.array([r[0] for r in rows])
    p = np.array([r[1] for r in rows])
    return g, p, np.stack([r[2] for r in rows]), np.stack([r[3] for r in rows]), [r[4] for r in rows], [r[5] for r in rows]


def test_alignment_raises_cross_position_similarity(table):
    g, p, raw, al, out, _ = table
    assert all(o.usable for o in out)
    c_raw, c_al = position_correlation(raw, g, p), position_correlation(al, g, p)
    for gesture in GESTURES:
        assert np.mean(list(c_al[gesture].values())) > np.mean(list(c_raw[gesture].values())), gesture
    m_raw, m_al = metrics_of(raw, g, p), metrics_of(al, g, p)
    assert m_al["CentroidSpread"] < m_raw["CentroidSpread"] and m_al["CSI"] < m_raw["CSI"]
    acc_raw = nearest_centroid_accuracy(raw, g, p, ("P1",))[0]
    acc_al = nearest_centroid_accuracy(al, g, p, ("P1",))[0]
    assert acc_al >= acc_raw and acc_al > 0.8, (acc_raw, acc_al)


def test_user_position_tracks_the_hand(table):
    *_, out, meta = table

    def err(est):
        return np.array([[u.range_m - m["distance_m"], u.azimuth_deg - m["azimuth_deg"],
                          u.elevation_deg - m["elevation_deg"]] for u, m in zip(est, meta)])

    user, centre = err([o.user for o in out]), err([o.centre for o in out])
    med, med_centre = np.median(np.abs(user), axis=0), np.median(np.abs(centre), axis=0)
    # paper preset (docs/features.md): front of the moving cloud 2-5 cm, < 1.6 deg (the issue's
    # target: < 10 cm, < 3 deg); the moving-cloud centroid of eq. (rt_centroid) 10-15 cm behind
    # the hand (forearm, upper arm)
    assert med[0] < 0.10 and med[1] < 3.0 and med[2] < 3.0, med
    assert med[0] < med_centre[0] - 0.02, (med, med_centre)
    assert np.median(centre[:, 0]) > 0.05  # the centroid's bias is behind the hand


def test_left_and_right_stay_distinct(table):
    g, p, _, _, out, meta = table
    travel = np.array([lateral_travel(o) for o in out])
    dist = np.array([m["distance_m"] for m in meta])
    left, right = g == "swipe_left", g == "swipe_right"
    ref = np.sign(np.median(travel[left & (p == "P1")]))
    # every single sample within 3.5 m (P1-P4); farther, angle noise (which grows as SNR falls)
    # times the range blurs single-sample lateral travel, so there only the median sign is asserted
    near = dist < 3.5
    assert np.all(np.sign(travel[left & near]) == ref) and np.all(np.sign(travel[right & near]) == -ref)
    assert np.sign(np.median(travel[left & ~near])) == ref and np.sign(np.median(travel[right & ~near])) == -ref
