"""End to end on the simulator: waveman.scene -> features -> training -> accuracy far above chance."""

import numpy as np
import pytest

from waveman.features.featurize import extract_features
from waveman.io.dataset import write_dataset
from waveman.labels import GESTURES
from waveman.methods import method
from waveman.scene.simulate import simulate_sample
from waveman.train.config import TrainConfig
from waveman.train.fit import fit

from conftest import TINY_ENH


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    samples = []
    for pos, d, az in (("P1", 1.5, 0.0), ("P2", 2.0, 30.0)):
        for g in GESTURES:
            for rep in range(6):
                s = simulate_sample(g, position=pos, distance_m=d, azimuth_deg=az, participant=("S1", "S2")[rep % 2],
                                    repetition=rep, seed=1000 * rep + GESTURES.index(g) + 7 * int(pos[1]))
                samples.append(s)
    return write_dataset(tmp_path_factory.mktemp("sim") / "sim.h5", samples)


def test_quick_training_on_simulated_gestures_beats_chance(simulated):
    fs = extract_features(simulated, method("ours").spec(), progress=False)
    rep = fs.meta["repetition"]
    tr, te = np.flatnonzero(rep < 4), np.flatnonzero(rep >= 4)
    res = fit(fs, tr, method="ours", test_idx=te, train_config=TrainConfig.for_method("ours", epochs=30, batch_size=16),
              enhancer_config=TINY_ENH, progress=False, num_threads=1)
    # five gestures: chance is 0.2
    assert res.metrics["gesture_accuracy"] >= 0.6, res.metrics
