import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
import synth  # noqa: E402

from waveman.features.featurize import extract_features  # noqa: E402
from waveman.methods import method  # noqa: E402
from waveman.train.config import TrainConfig  # noqa: E402
from waveman.train.enhancer import EnhancerConfig  # noqa: E402
from waveman.train.fit import fit  # noqa: E402

SEEN = ["P1", "P3", "P5"]


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def dataset_path(tmp_path_factory):
    return synth.write(tmp_path_factory.mktemp("data") / "syn.h5", per_cell=6, reject=4, seed=0)


@pytest.fixture(scope="session")
def features(dataset_path):
    return extract_features(dataset_path, method("ours").spec(), progress=False)


@pytest.fixture(scope="session")
def split(features):
    pos = features.meta["position"]
    return np.flatnonzero(np.isin(pos, SEEN)), np.flatnonzero(~np.isin(pos, SEEN))


TINY_ENH = EnhancerConfig(iterations=15, batch_size=8)


@pytest.fixture(scope="session")
def trained(features, split):
    """One quick 'ours' model (alignment + enhancer + DBCA), shared by the pipeline tests."""
    torch.set_num_threads(1)
    cfg = TrainConfig.for_method("ours", epochs=20, seed=0)
    return fit(features, split[0], method="ours", test_idx=split[1], train_config=cfg, enhancer_config=TINY_ENH,
               progress=False, num_threads=1)
