"""The training configuration (:class:`TrainConfig`) and the training schedules (:data:`PRESETS`).

A TrainConfig is resolved from a registered method (:mod:`waveman.methods`), a schedule and any
overrides, and is written beside every checkpoint (``config.json``) and into every bundle.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Sequence

from ..configio import ConfigError, from_dict, to_dict
from ..methods import METHODS, method
from ..models.registry import list_models
from .adapt import ADAPT_MODES, PROPAGATE_ALPHA, SELF_TRAIN_EPOCHS, SELF_TRAIN_KEEP
from .augment import AugmentConfig
from .enhancer import EnhancerConfig

@dataclass(frozen=True)
class TrainConfig:
    """The resolved training configuration (written beside every checkpoint as config.json).

    ``reject_class``: when the training split holds reject motions (label ``"none"``), learn them
    as one more class. ``confidence_threshold``: a top probability below it answers ``"none"``.
    """

    method: str = "ours"
    model: str = "gesturenet"
    attention: str = "dbca"
    enhance: bool = True
    align_method: str = "paper"
    epochs: int = 70
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.0
    seed: int = 0
    reject_class: bool = True
    confidence_threshold: float = 0.0
    model_kwargs: dict = field(default_factory=dict)
    #: Training-time augmentation of the input batches (:class:`waveman.train.augment.AugmentConfig`
    #: fields); empty = off. ``label_smoothing``: of the cross-entropy loss. Both are left out of
    #: ``to_dict`` at their defaults, so configs and checkpoints of plain training are unchanged.
    augment: dict = field(default_factory=dict)
    label_smoothing: float = 0.0
    #: Test-time adaptation (:mod:`waveman.train.adapt`; ``fit``/``evaluate`` then need ``sessions``):
    #: ``"online"``: trained on session-centred inputs, answered with session centring and AdaBN, which
    #: the runtime keeps causally (``waveman serve --adapt online``, :mod:`waveman.runtime.adapt`);
    #: ``"self-pooled"``: session centring, AdaBN and self-training on the pooled answers of all test
    #: sessions; ``"co-pooled"``: the same with pseudo-labels from the product with a teacher's answers.
    #: Left out of ``to_dict`` at ``"none"``.
    adapt: str = "none"
    #: Self-training (``adapt`` ``"self-pooled"``, ``"co-pooled"``): the share of each
    #: class's pseudo-labels kept, the most confident, and the fine-tuning epochs of each round.
    #: Left out of ``to_dict`` at their defaults.
    self_train_keep: float = SELF_TRAIN_KEEP
    self_train_epochs: int = SELF_TRAIN_EPOCHS
    #: With an ``adapt`` other than ``"none"``: the answers of each test session smoothed over its
    #: ``propagate_k`` nearest neighbours with weight ``propagate_alpha``
    #: (:func:`waveman.train.adapt.propagate`); 0 = off. Left out of ``to_dict`` at their defaults.
    propagate_k: int = 0
    propagate_alpha: float = PROPAGATE_ALPHA

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"train.method: {self.method!r} is not one of {list(METHODS)}")
        if self.align_method not in ("paper", "rigid", "none"):
            raise ConfigError(f"train.align_method: {self.align_method!r} is not one of paper, rigid, none")
        if self.model not in list_models():
            raise ConfigError(f"train.model: {self.model!r} is not one of {list_models()}")
        for k in ("epochs", "batch_size"):
            if getattr(self, k) < 1:
                raise ConfigError(f"train.{k}: must be >= 1, got {getattr(self, k)}")
        if not self.lr > 0:
            raise ConfigError(f"train.lr: must be > 0, got {self.lr}")
        if not 0.0 <= self.confidence_threshold < 1.0:
            raise ConfigError(f"train.confidence_threshold: must be in [0, 1), got {self.confidence_threshold}")
        if not isinstance(self.augment, dict):
            raise ConfigError(f"train.augment: expected a table, got {type(self.augment).__name__}")
        AugmentConfig.from_dict(dict(self.augment))  # unknown keys / bad values: ConfigError naming the field
        if not 0.0 <= self.label_smoothing < 1.0:
            raise ConfigError(f"train.label_smoothing: must be in [0, 1), got {self.label_smoothing}")
        if self.adapt not in ADAPT_MODES:
            raise ConfigError(f"train.adapt: {self.adapt!r} is not one of {list(ADAPT_MODES)}")
        if not 0.0 < self.self_train_keep <= 1.0:
            raise ConfigError(f"train.self_train_keep: must be in (0, 1], got {self.self_train_keep}")
        if not isinstance(self.self_train_epochs, int) or isinstance(self.self_train_epochs, bool) \
                or self.self_train_epochs < 1:
            raise ConfigError(f"train.self_train_epochs: must be an integer >= 1, got {self.self_train_epochs!r}")
        if not isinstance(self.propagate_k, int) or isinstance(self.propagate_k, bool) or self.propagate_k < 0:
            raise ConfigError(f"train.propagate_k: must be an integer >= 0, got {self.propagate_k!r}")
        if self.adapt == "online" and self.enhance:
            raise ConfigError("train.adapt='online': the runtime centres the classifier's input on its session, "
                              "which a model with the enhancer does not take; train without it (--no-enhance, "
                              "or method alignment)")
        if self.propagate_k and self.adapt in ("none", "online"):
            raise ConfigError("train.propagate_k: smooths the answers within each test session; it needs an offline "
                              f"adapt mode ({' | '.join(m for m in ADAPT_MODES if m not in ('none', 'online'))}), "
                              f"not adapt={self.adapt!r}")
        if not 0.0 < self.propagate_alpha < 1.0:
            raise ConfigError(f"train.propagate_alpha: must be in (0, 1), got {self.propagate_alpha}")

    @classmethod
    def for_method(cls, name: str, **overrides: Any) -> "TrainConfig":
        """The registered method ``name``'s model, attention, enhancer and alignment, with ``overrides``
        (None values keep the method's own)."""
        m = method(name)
        base = cls(method=m.name, model=m.model, attention=m.attention, enhance=m.enhance,
                   align_method=m.align_method, reject_class=m.reject_class)
        return replace(base, **{k: v for k, v in overrides.items() if v is not None})

    @classmethod
    def from_dict(cls, data: dict[str, Any], section: str = "train") -> "TrainConfig":
        return from_dict(cls, data, section)

    def to_dict(self) -> dict[str, Any]:
        d = to_dict(self)
        for k, default in (("augment", {}), ("label_smoothing", 0.0), ("adapt", "none"),
                           ("self_train_keep", SELF_TRAIN_KEEP), ("self_train_epochs", SELF_TRAIN_EPOCHS),
                           ("propagate_k", 0), ("propagate_alpha", PROPAGATE_ALPHA)):
            if d[k] == default:
                del d[k]
        return d

    def model_options(self, num_classes: int, input_shape: Sequence[int]) -> dict[str, Any]:
        kw: dict[str, Any] = {"num_classes": num_classes, "in_channels": int(input_shape[0]),
                              "input_size": (int(input_shape[1]), int(input_shape[2])), **self.model_kwargs}
        if self.model == "gesturenet":
            kw.setdefault("attention", self.attention)
        return kw


#: Spectrogram augmentation of the aligned methods on recordings (:class:`waveman.train.augment.AugmentConfig`
#: fields; the cross-distance protocol's ``training="augmented"``). Only the aligned pipeline is
#: augmented: its windows are centred on the gesture, so a scale about the window centre is a scale
#: about the gesture centre (the baseline's room-scale raw windows are not).
AUGMENT: dict[str, Any] = {"scale": 0.2, "speed": 0.2, "time_stretch": 0.2, "time_shift": 0.1, "offset_m": 0.05,
                           "keep": [0.4, 1.0]}

#: The adopted real-data recipe as the runtime serves it (``waveman train --recipe real``, the
#: default for IWR1443 datasets): the aligned pipeline without the enhancer, five channels with the
#: session-referenced SNR, point dropout down to 0.1, trained on session-centred inputs whose
#: statistics the runtime keeps causally (``adapt="online"``). The offline steps of the measured
#: recipe (pooled co-training with the raw pipeline, neighbourhood smoothing) need the whole test
#: set and are not part of it.
REAL_RECIPE: dict[str, Any] = {"method": "alignment", "channels": ("DT", "XT", "YT", "ZT", "ST"),
                               "train": {"augment": {**AUGMENT, "keep": [0.1, 1.0]}, "adapt": "online"}}

#: The training schedules (``--preset``): ``paper`` is the paper's (70 epochs, Sec. IV-D-2);
#: ``quick`` is for tests and CI smoke runs.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"train": {}, "enhancer": {}},
    "quick": {"train": {"epochs": 8}, "enhancer": {"iterations": 60}},
}


def schedule(preset: str) -> dict[str, Any]:
    """The training schedule ``preset`` (:data:`PRESETS`); ValueError naming the valid ones."""
    if preset not in PRESETS:
        raise ValueError(f"preset: unknown schedule {preset!r}; choose one of {list(PRESETS)}")
    return PRESETS[preset]


def schedule_epochs(preset: str, epochs: int | None) -> int:
    """The epochs of schedule ``preset``, or ``epochs`` when given."""
    if epochs is not None:
        return int(epochs)
    return int(schedule(preset)["train"].get("epochs", TrainConfig.epochs))


def schedule_enhancer(preset: str, iterations: int | None = None) -> EnhancerConfig:
    """The enhancer settings of schedule ``preset``, with ``iterations`` overridden when given."""
    kw = dict(schedule(preset)["enhancer"])
    if iterations is not None:
        kw["iterations"] = int(iterations)
    return replace(EnhancerConfig(), **kw)
