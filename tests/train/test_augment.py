"""Training-time augmentation of spectrogram batches (waveman.train.augment) and its hook in fit."""

import json

import numpy as np
import pytest
import torch

from waveman.configio import ConfigError
from waveman.features.spectrogram import FeatureConfig
from waveman.train.augment import AugmentConfig, Augmenter, make_augmenter
from waveman.train.config import TrainConfig
from waveman.train.fit import fit

from conftest import TINY_ENH

FC = FeatureConfig()  # channels DT, XT, ZT; 32 bins x 32 time steps; count weights, max-normalised
ALL = dict(scale=0.2, speed=0.2, time_stretch=0.2, time_shift=0.1, offset_m=0.05, keep=(0.4, 1.0))


def _blob(h0: float, t0: float, sh: float = 1.5, st: float = 1.5, n: int = 1, c: int = 3) -> torch.Tensor:
    h = torch.arange(32.0).view(32, 1)
    t = torch.arange(32.0).view(1, 32)
    x = torch.exp(-0.5 * (((h - h0) / sh) ** 2 + ((t - t0) / st) ** 2))
    return x.expand(n, c, 32, 32).clone()


def _centroid(img: torch.Tensor, axis: int) -> float:
    w = img.sum(dim=1 - axis)
    return float((w * torch.arange(32.0)).sum() / w.sum())


def _spread(img: torch.Tensor, axis: int) -> float:
    w = img.sum(dim=1 - axis)
    m = (w * torch.arange(32.0)).sum() / w.sum()
    return float(torch.sqrt((w * (torch.arange(32.0) - m) ** 2).sum() / w.sum()))


# -- options -----------------------------------------------------------------------------------

@pytest.mark.parametrize("bad, field", [
    ({"scale": 1.5}, "train.augment.scale"), ({"speed": -0.1}, "train.augment.speed"),
    ({"time_stretch": 1.0}, "train.augment.time_stretch"), ({"time_shift": 2.0}, "train.augment.time_shift"),
    ({"offset_m": -0.1}, "train.augment.offset_m"), ({"keep": [0.0, 1.0]}, "train.augment.keep"),
    ({"keep": [0.9, 0.5]}, "train.augment.keep"), ({"prob": 1.5}, "train.augment.prob"),
    ({"stretch": 0.2}, "train.augment.stretch"), ({"scale": "big"}, "train.augment.scale"),
])
def test_bad_augment_values_name_the_field(bad, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        TrainConfig(augment=bad)


def test_bad_label_smoothing_and_augment_type():
    with pytest.raises(ConfigError, match=r"train\.label_smoothing"):
        TrainConfig(label_smoothing=1.0)
    with pytest.raises(ConfigError, match=r"train\.augment"):
        TrainConfig(augment=[0.2])


def test_defaults_leave_the_saved_config_unchanged():
    d = TrainConfig.for_method("ours").to_dict()
    assert "augment" not in d and "label_smoothing" not in d  # config.json / checkpoints as before
    d2 = TrainConfig.for_method("ours", augment={"scale": 0.1}, label_smoothing=0.1).to_dict()
    assert d2["augment"] == {"scale": 0.1} and d2["label_smoothing"] == 0.1
    assert TrainConfig.from_dict(json.loads(json.dumps(d2))) == TrainConfig.for_method(
        "ours", augment={"scale": 0.1}, label_smoothing=0.1)
    assert make_augmenter({}, FC) is None and make_augmenter({"keep": [1.0, 1.0]}, FC) is None


# -- what each option does to a known instance ------------------------------------------------------

def test_time_stretch_moves_a_column_about_the_centre():
    x = _blob(16.0, 24.0)
    k = 0.8
    y = Augmenter.warp(x, torch.ones(1, 3), torch.zeros(1, 3), torch.tensor([k]), torch.zeros(1))
    centre = 15.5  # pixel-centre coordinates: the time axis is stretched about the middle of the window
    assert _centroid(y[0, 0], 1) == pytest.approx(centre + (24.0 - centre) * k, abs=0.15)
    assert _spread(y[0, 0], 1) == pytest.approx(_spread(x[0, 0], 1) * k, rel=0.1)
    assert _centroid(y[0, 0], 0) == pytest.approx(16.0, abs=0.05)  # the bin axis is untouched
    # a shift of 0.25 half-windows = 4 time steps
    y = Augmenter.warp(x, torch.ones(1, 3), torch.zeros(1, 3), torch.ones(1), torch.tensor([-0.25]))
    assert _centroid(y[0, 0], 1) == pytest.approx(20.0, abs=0.1)


def test_spatial_scale_widens_positions_and_velocities_about_the_window_centre():
    aug = Augmenter(AugmentConfig(scale=0.2), FC)
    x = _blob(20.0, 16.0, sh=2.0, n=256)
    y = aug(x, torch.Generator().manual_seed(0))
    # every channel: the blob's offset from the bin-axis centre (15.5) and its width scale by the same a
    for b in range(0, 256, 37):
        a = (_centroid(y[b, 1], 0) - 15.5) / (20.0 - 15.5)
        assert 0.8 - 0.02 <= a <= 1.2 + 0.02
        assert _spread(y[b, 1], 0) / _spread(x[b, 1], 0) == pytest.approx(a, abs=0.05)
        assert (_centroid(y[b, 0], 0) - 15.5) / (20.0 - 15.5) == pytest.approx(a, abs=0.02)  # DT: v ~ amplitude
        assert (_centroid(y[b, 2], 0) - 15.5) / (20.0 - 15.5) == pytest.approx(a, abs=0.02)
        assert _centroid(y[b, 1], 1) == pytest.approx(16.0, abs=0.05)  # time untouched
    assert torch.allclose(y.amax(dim=(2, 3)), x.amax(dim=(2, 3)))  # the peak normalisation is kept


def test_speed_scales_only_the_velocity_axis():
    aug = Augmenter(AugmentConfig(speed=0.2), FC)
    x = _blob(22.0, 16.0, n=64)
    y = aug(x, torch.Generator().manual_seed(1))
    s = [(_centroid(y[b, 0], 0) - 15.5) / 6.5 for b in range(64)]
    assert min(s) >= 0.78 and max(s) <= 1.22 and np.std(s) > 0.05
    assert torch.allclose(y[:, 1:], x[:, 1:])


def test_the_snr_channel_follows_neither_scale_nor_speed_nor_offset():
    fc = FeatureConfig(channels=("DT", "XT", "ST"))
    aug = Augmenter(AugmentConfig(scale=0.2, speed=0.2, offset_m=0.1), fc)
    x = _blob(22.0, 16.0, n=64)
    y = aug(x, torch.Generator().manual_seed(2))
    assert torch.allclose(y[:, 2], x[:, 2])  # a point's SNR is not a position or a speed
    assert not torch.allclose(y[:, :2], x[:, :2])


def test_point_dropout_thins_counts_by_the_keep_probability():
    gen = torch.Generator().manual_seed(0)
    x = torch.zeros(200, 1, 32, 32)
    x[:, 0, 10:14, :] = 1.0  # 4 equal cells per column
    dens = torch.full((200,), 40.0)  # -> 10 points per cell
    for p in (0.4, 0.7, 1.0):
        out = Augmenter.thin(x, torch.full((200,), p), dens, gen)
        assert float(out.sum() / x.sum()) == pytest.approx(p, abs=0.02)
    out = Augmenter.thin(x, torch.full((200,), 0.5), dens, gen)
    kept = out.numpy() * 10  # in points: whole points survive, between 0 and the cell's 10
    assert np.allclose(kept, np.round(kept), atol=1e-4) and kept.min() >= 0 and kept.max() <= 10
    assert np.all(kept[:, 0, :10] == 0) and np.all(kept[:, 0, 14:] == 0)  # nothing appears in empty cells


def test_same_generator_same_output_and_prob_zero_is_identity():
    aug = Augmenter(AugmentConfig(**ALL), FC)
    x = torch.rand(16, 3, 32, 32)
    d = torch.full((16,), 20.0)
    a = aug(x, torch.Generator().manual_seed(3), d)
    assert torch.equal(a, aug(x, torch.Generator().manual_seed(3), d)) and not torch.equal(a, x)
    assert torch.equal(Augmenter(AugmentConfig(**ALL, prob=0.0), FC)(x, torch.Generator().manual_seed(3), d), x)


# -- the hook in fit ---------------------------------------------------------------------------

def _fit(features, split, **over):
    cfg = TrainConfig.for_method("ours", epochs=3, seed=0, **over)
    return fit(features, split[0], method="ours", test_idx=split[1], train_config=cfg, enhancer_config=TINY_ENH,
               progress=False, num_threads=1, device="cpu")


def test_augmentation_off_is_bit_identical(features, split):
    plain = _fit(features, split)
    off = _fit(features, split, augment={}, label_smoothing=0.0)
    inactive = _fit(features, split, augment={"scale": 0.0, "keep": [1.0, 1.0]})
    for r in (off, inactive):
        assert r.history == plain.history
        for (k, v), v2 in zip(plain.model.state_dict().items(), r.model.state_dict().values()):
            assert torch.equal(v, v2), k
        assert np.array_equal(r.predictions["prob"], plain.predictions["prob"])


def test_augmented_training_is_deterministic_and_differs(features, split, tmp_path):
    a = _fit(features, split, augment=dict(ALL), label_smoothing=0.1)
    b = _fit(features, split, augment=dict(ALL), label_smoothing=0.1)
    plain = _fit(features, split)
    assert a.history == b.history and a.history != plain.history
    assert np.array_equal(a.predictions["prob"], b.predictions["prob"])
    assert a.config.to_dict()["augment"] == dict(ALL) and a.config.to_dict()["label_smoothing"] == 0.1
