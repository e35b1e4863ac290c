"""The training configuration and schedules (waveman.train.config)."""

import pytest

from waveman.configio import ConfigError
from waveman.methods import METHODS
from waveman.train.config import PRESETS, TrainConfig, schedule, schedule_enhancer, schedule_epochs
from waveman.train.enhancer import EnhancerConfig


def test_train_config_validation():
    with pytest.raises(ConfigError, match="train.epochs"):
        TrainConfig.for_method("ours", epochs=0)
    with pytest.raises(ValueError, match="unknown 'magic'"):
        TrainConfig.for_method("magic")
    with pytest.raises(ConfigError, match=r"train\.method: 'magic' is not one of \[.*'ours'"):
        TrainConfig(method="magic")
    with pytest.raises(ConfigError, match=r"train\.align_method"):
        TrainConfig(align_method="turned")
    assert TrainConfig.for_method("baseline").attention == "none"
    cfg = TrainConfig.for_method("ours")
    assert (cfg.epochs, cfg.batch_size, cfg.lr) == (70, 64, 1e-3)  # Section IV-D-2


@pytest.mark.parametrize("name", list(METHODS))
def test_for_method_takes_the_registered_methods_fields_and_round_trips(name):
    m = METHODS[name]
    cfg = TrainConfig.for_method(name)
    assert (cfg.method, cfg.model, cfg.attention, cfg.enhance, cfg.align_method, cfg.reject_class) == (
        m.name, m.model, m.attention, m.enhance, m.align_method, m.reject_class)
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg


def test_for_method_overrides_win_and_none_keeps_the_methods_own():
    cfg = TrainConfig.for_method("alignment", attention="se", epochs=None, enhance=None)
    assert (cfg.method, cfg.attention, cfg.enhance, cfg.epochs) == ("alignment", "se", False, 70)
    cfg = TrainConfig.for_method("alignment")
    assert (cfg.attention, cfg.enhance, cfg.method) == ("none", False, "alignment")


def test_schedules():
    assert list(PRESETS) == ["paper", "quick"]
    assert schedule_epochs("paper", None) == 70 and schedule_epochs("quick", None) == 8
    assert schedule_epochs("quick", 3) == 3
    assert schedule_enhancer("quick").iterations == 60
    assert schedule_enhancer("paper") == EnhancerConfig()
    assert schedule_enhancer("quick", iterations=5).iterations == 5
    with pytest.raises(ValueError, match=r"unknown schedule 'full'; choose one of \['paper', 'quick'\]"):
        schedule("full")
