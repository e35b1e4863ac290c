"""Training and evaluating a recognition model (Section IV-D-2: Adam, lr 1e-3, batch 64, 70 epochs).

The Python entry point the evaluation protocol calls per configuration::

    feats = extract_features(ds, method_spec("ours"))        # once per dataset and input
    res = fit(feats, train_idx, method="ours", test_idx=test_idx, seed=0)
    res.metrics["accuracy"], res.predictions["pred"]           # saved-prediction arrays
    res.save("runs/x/model.wvm")                                # a one-file bundle

Methods: ``ours`` (alignment + enhancer + GestureNet/DBCA), ``baseline`` (Ours-Basic: raw
spectrograms, no alignment, no enhancement, no attention) and the four reproduced methods
``ts-drspa``, ``di-gesture``, ``shufflenet-traj``, ``5d-dcn``. ``attention``, ``enhance`` and
``align_method`` override a method's defaults (the ablation of Table III).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ..configio import ConfigError, from_dict, to_dict
from ..labels import GESTURES, NONE
from ..models.registry import create, list_models
from .adapt import (ADAPT_MODES, PROPAGATE_ALPHA, SELF_TRAIN_ANCHORS, SELF_TRAIN_EPOCHS, SELF_TRAIN_KEEP,
                    SELF_TRAIN_LR_SCALE, SELF_TRAINING_MODES, adapt_batchnorm, centre_sessions, propagate,
                    reference_snr, self_train, self_train_pooled, session_ids, session_means, session_seed)
from .augment import make_augmenter
from .data import METHOD_SPECS, FeatureSet, extract_features, is_reject, method_spec
from .enhancer import EnhancerConfig, apply_enhancer, fit_enhancer

METHODS = tuple(METHOD_SPECS)

#: (model, attention, enhance) of each method.
METHOD_DEFAULTS: dict[str, tuple[str, str, bool]] = {
    "ours": ("gesturenet", "dbca", True),
    "baseline": ("gesturenet", "none", False),
    "ts-drspa": ("ts-drspa", "none", False),
    "di-gesture": ("di-gesture", "none", False),
    "shufflenet-traj": ("shufflenet-traj", "none", False),
    "5d-dcn": ("5d-dcn", "none", False),
}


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
    #: ``"session"``: unsupervised per-session adaptation when testing (session centring + AdaBN);
    #: ``"self"``: the same plus self-training on each session's balanced, confident answers;
    #: ``"self-pooled"``: self-training on the pooled answers of all test sessions at once
    #: (:mod:`waveman.train.adapt`; ``fit``/``evaluate`` then need ``sessions``). Left out of
    #: ``to_dict`` at ``"none"``.
    adapt: str = "none"
    #: Self-training (``adapt`` ``"self"``, ``"self-pooled"``, ``"co-pooled"``): the share of each
    #: class's pseudo-labels kept, the most confident, and the fine-tuning epochs of each round.
    #: Left out of ``to_dict`` at their defaults.
    self_train_keep: float = SELF_TRAIN_KEEP
    self_train_epochs: int = SELF_TRAIN_EPOCHS
    #: With an ``adapt`` other than ``"none"``: the answers of each test session smoothed over its
    #: ``propagate_k`` nearest neighbours with weight ``propagate_alpha``
    #: (:func:`waveman.train.adapt.propagate`); 0 = off. Left out of ``to_dict`` at their defaults.
    propagate_k: int = 0
    propagate_alpha: float = PROPAGATE_ALPHA
    #: Views of the training instances, featurised from the dataset's point clouds: each training row is
    #: shown, at random and with equal odds, as recorded or as one of its views. Farther views: every
    #: reflection this many dB weaker (:func:`waveman.features.attenuate.attenuate`; the radar equation's
    #: 40 log10(R'/R)). Turned views: as if made facing this many degrees off the radar's axis
    #: (``FeatureSpec.yaw_deg``, :func:`waveman.features.align.turn`). Empty = off, left out of ``to_dict``.
    far_views_db: tuple[float, ...] = ()
    yaw_views_deg: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"train.method: {self.method!r} is not one of {list(METHODS)}")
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
        from .augment import AugmentConfig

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
        if self.propagate_k and self.adapt == "none":
            raise ConfigError("train.propagate_k: smooths the answers within each test session; it needs an adapt "
                              f"mode ({' | '.join(m for m in ADAPT_MODES if m != 'none')}), not adapt='none'")
        if not 0.0 < self.propagate_alpha < 1.0:
            raise ConfigError(f"train.propagate_alpha: must be in (0, 1), got {self.propagate_alpha}")
        for k, what, ok in (("far_views_db", "losses in dB > 0", lambda v: v > 0),
                            ("yaw_views_deg", "angles in degrees, non-zero, within +-90", lambda v: 0 < abs(v) <= 90)):
            views = list(getattr(self, k))
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and ok(v)
                       for v in views) or len(set(views)) != len(views):
                raise ConfigError(f"train.{k}: distinct finite {what}, got {views}")
            object.__setattr__(self, k, tuple(float(v) for v in views))  # a list from JSON or TOML

    @classmethod
    def for_method(cls, method: str, **overrides: Any) -> "TrainConfig":
        if method not in METHOD_DEFAULTS:
            raise ValueError(f"method: unknown {method!r}; choose one of {list(METHODS)}")
        model, attention, enh = METHOD_DEFAULTS[method]
        base = cls(method=method, model=model, attention=attention, enhance=enh,
                   align_method=METHOD_SPECS[method]["align_method"])
        return replace(base, **{k: v for k, v in overrides.items() if v is not None})

    @classmethod
    def from_dict(cls, data: dict[str, Any], section: str = "train") -> "TrainConfig":
        return from_dict(cls, data, section)

    def to_dict(self) -> dict[str, Any]:
        d = to_dict(self)
        for k, default in (("augment", {}), ("label_smoothing", 0.0), ("adapt", "none"),
                           ("self_train_keep", SELF_TRAIN_KEEP), ("self_train_epochs", SELF_TRAIN_EPOCHS),
                           ("propagate_k", 0), ("propagate_alpha", PROPAGATE_ALPHA), ("far_views_db", []),
                           ("yaw_views_deg", [])):
            if d[k] == default:
                del d[k]
        return d

    def model_options(self, num_classes: int, input_shape: Sequence[int]) -> dict[str, Any]:
        kw: dict[str, Any] = {"num_classes": num_classes, "in_channels": int(input_shape[0]),
                              "input_size": (int(input_shape[1]), int(input_shape[2])), **self.model_kwargs}
        if self.model == "gesturenet":
            kw.setdefault("attention", self.attention)
        return kw


#: ``--preset``: ``paper`` is the paper's schedule; ``quick`` is for tests and CI smoke runs.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"train": {}, "enhancer": {}},
    "quick": {"train": {"epochs": 8}, "enhancer": {"iterations": 60}},
}


@dataclass
class TrainResult:
    """What :func:`fit` returns: the trained modules, the input spec and the measured scores.

    ``predictions`` (for ``test_idx``): ``index`` (dataset rows), ``true`` / ``pred`` (label
    strings), ``prob`` (N, K) class probabilities (zeros for unusable input), ``usable``.
    """

    model: torch.nn.Module
    enhancer: torch.nn.Module | None
    classes: list[str]
    spec: Any  # FeatureSpec
    config: TrainConfig
    enhancer_config: EnhancerConfig | None
    history: list[dict[str, float]]
    metrics: dict[str, Any]
    predictions: dict[str, np.ndarray]
    train_idx: np.ndarray
    data_source: dict[str, Any]
    enhancer_log: dict[str, Any] | None = None
    out_dir: Path | None = None

    def pipeline(self):
        from ..pipeline import Pipeline

        if self.config.adapt != "none":
            raise ValueError(f"train.adapt={self.config.adapt!r}: the model expects session-centred inputs and "
                             "per-session BatchNorm statistics, which the runtime pipeline does not keep")
        return Pipeline(spec=self.spec, model=self.model, classes=self.classes, enhancer=self.enhancer,
                        model_name=self.config.model, model_kwargs=self.config.model_options(
                            len(self.classes), self.spec.shape),
                        enhancer_kwargs=self.enhancer_config.generator_kwargs() if self.enhancer is not None else None,
                        confidence_threshold=self.config.confidence_threshold,
                        metadata=self.bundle_metadata())

    def bundle_metadata(self) -> dict[str, Any]:
        return {"train": self.config.to_dict(),
                "enhancer": self.enhancer_config.to_dict() if self.enhancer_config else None,
                "data": self.data_source, "seed": self.config.seed, "git_revision": git_revision(),
                "metrics": {k: v for k, v in self.metrics.items() if isinstance(v, (int, float, str, dict))},
                "num_train": int(len(self.train_idx))}

    def save(self, path: str | Path) -> Path:
        return self.pipeline().save(path)


def git_revision() -> str:
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, check=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def resolve_device(device: str | None) -> str:
    if device in (None, "auto"):
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {device!r}: CUDA is not available on this machine")
    return device


def _class_list(train_labels: np.ndarray, all_labels: np.ndarray, labels: Sequence[str] | None,
                reject_class: bool) -> list[str]:
    present = {str(v) for v in train_labels}
    if labels is None:
        everything = {str(v) for v in all_labels} - {NONE}
        labels = [g for g in GESTURES if g in everything] + sorted(everything - set(GESTURES))
    labels = [str(v) for v in labels if str(v) != NONE]
    missing = [c for c in labels if c not in present]
    if missing:
        raise ValueError(f"training split has no sample of class(es) {missing}; every class needs training data")
    extra = sorted(present - set(labels) - {NONE})
    if extra:
        raise ValueError(f"training split has class(es) {extra} outside the label list {labels}")
    if len(labels) < 2:
        raise ValueError(f"training split has a single class {labels}; need at least two")
    if reject_class and NONE in present:
        labels = labels + [NONE]
    return labels


def _as_featureset(data, spec, cache_dir, progress) -> FeatureSet:
    if isinstance(data, FeatureSet):
        return data
    if isinstance(data, dict):
        return FeatureSet.from_arrays(data["x"], data["labels"], spec, data.get("meta"), data.get("usable"))
    return extract_features(data, spec, cache_dir=cache_dir, progress=progress)


def _referenced(fs: FeatureSet, sessions) -> FeatureSet:
    """``fs`` with its ST channel referenced to each row's session when its spec asks for it
    (``FeatureConfig.snr_reference``; :func:`~waveman.train.adapt.reference_snr`)."""
    f = fs.spec.features if fs.spec.kind == "spectrum" else None
    if f is None or f.snr_reference == "none":
        return fs
    if sessions is None:
        raise ValueError("features.snr_reference='session' needs the session of every row (sessions=...)")
    x, _ = reference_snr(fs.x, session_ids(sessions, len(fs)), f.channels.index("ST"))
    return replace(fs, x=x)


def _views(fs: FeatureSet, cfg: "TrainConfig", sessions, cache_dir, progress: bool) -> list[FeatureSet]:
    """The FeatureSets of ``cfg.far_views_db`` and ``cfg.yaw_views_deg``: the rows of ``fs`` featurised
    from its dataset with every reflection that many dB weaker (``FeatureSpec.snr_loss_db``) or turned
    that far (``FeatureSpec.yaw_deg``), referenced like ``fs``."""
    specs = ([replace(fs.spec, snr_loss_db=fs.spec.snr_loss_db + d) for d in cfg.far_views_db]
             + [replace(fs.spec, yaw_deg=a) for a in cfg.yaw_views_deg])
    if not specs:
        return []
    path = fs.source.get("path")
    if not path:
        raise ValueError("train.far_views_db / yaw_views_deg: the views are made from the point clouds; pass a "
                         "dataset or its FeatureSet, not bare arrays")
    return [_referenced(extract_features(path, spec, cache_dir=cache_dir, progress=progress), sessions)
            for spec in specs]


def _check_features(fs: FeatureSet, spec, model_name: str) -> None:
    if fs.x.ndim != 4:
        raise ValueError(f"features: expected (N, C, H, T), got shape {fs.x.shape}")
    if tuple(fs.x.shape[1:]) != tuple(fs.spec.shape):
        raise ValueError(f"features: arrays have shape {fs.x.shape[1:]} per sample but their spec says "
                         f"{fs.spec.shape} (mismatched channel count?)")
    if fs.spec.kind != spec.kind:
        raise ValueError(f"model {model_name!r} reads {spec.kind!r} input, the features are {fs.spec.kind!r}")
    # the method's channels must all be there; more are extra input (the model is built for fs.spec)
    missing = [c for c in spec.features.channels if c not in fs.spec.features.channels] if fs.spec.kind == "spectrum" else []
    if missing:
        raise ValueError(f"model {model_name!r} expects {len(spec.features.channels)} channels "
                         f"{list(spec.features.channels)}, the features have {fs.x.shape[1]} "
                         f"{list(fs.spec.features.channels)} (missing {missing})")


def _index(idx, n: int, name: str) -> np.ndarray:
    idx = np.asarray(idx if idx is not None else [], dtype=np.int64).reshape(-1)
    if idx.size and (idx.min() < -n or idx.max() >= n):
        raise ValueError(f"{name}: indices out of range for {n} samples")
    return idx % n if n else idx


def fit(data, train_idx=None, *, method: str = "ours", test_idx=None, seed: int = 0, epochs: int | None = None,
        preset: str = "paper", attention: str | None = None, enhance: bool | None = None,
        align_method: str | None = None, labels: Sequence[str] | None = None, device: str | None = "auto",
        out_dir: str | Path | None = None, progress: bool = True, num_threads: int | None = 2,
        train_config: TrainConfig | None = None, enhancer_config: EnhancerConfig | None = None,
        unlabelled_idx=None, cache_dir: str | Path | None = None, sessions=None, teacher=None) -> TrainResult:
    """Train one model and, if ``test_idx`` is given, evaluate it on those rows.

    ``data``: a :class:`FeatureSet` (preferred: featurise once, train many), a Dataset or a path
    (featurised here with the method's spec), or ``{"x": (N,C,H,T), "labels": [...]}``.
    ``train_idx`` defaults to every row. With ``out_dir``: config.json, a checkpoint per epoch
    (an interrupted run resumes from it), enhancer.pt, metrics.json, predictions.npz, model.wvm.
    ``sessions`` (one id per row; needed with ``adapt="session"`` or ``"self"``, and for features with
    ``snr_reference="session"``): see :mod:`waveman.train.adapt`.
    ``teacher`` (``adapt="co-pooled"``): another model's probabilities for the rows ``test_idx``, see :func:`evaluate`.
    Raises ValueError before any training for an empty split, a single class, a class without
    training samples, features whose shape does not match the method's input, or missing sessions.
    """
    if preset not in PRESETS:
        raise ValueError(f"preset: unknown {preset!r}; choose one of {list(PRESETS)}")
    p = PRESETS[preset]
    # Explicit arguments override the preset; an argument left at None keeps the preset's value.
    explicit = {k: v for k, v in dict(epochs=epochs, seed=seed, attention=attention, enhance=enhance,
                                      align_method=align_method).items() if v is not None}
    cfg = train_config or TrainConfig.for_method(method, **{**p["train"], **explicit})
    ecfg = enhancer_config or replace(EnhancerConfig(), **p["enhancer"])
    spec = method_spec(cfg.method, cfg.align_method)
    dev = resolve_device(device)
    if num_threads:
        torch.set_num_threads(int(num_threads))

    fs = _as_featureset(data, spec, cache_dir, progress)
    _check_features(fs, spec, cfg.model)
    n = len(fs)
    tr = _index(np.arange(n) if train_idx is None else train_idx, n, "train_idx")
    te = _index(test_idx, n, "test_idx") if test_idx is not None else None
    if tr.size == 0:
        raise ValueError("train split is empty")
    tr_ok = tr[fs.usable[tr]]
    if tr_ok.size == 0:
        raise ValueError(f"train split has {tr.size} samples but none is usable (alignment failed for all)")
    classes = _class_list(fs.labels[tr_ok], fs.labels, labels, cfg.reject_class)
    cls_of = {c: i for i, c in enumerate(classes)}
    keep = np.array([str(v) in cls_of for v in fs.labels[tr_ok]], bool)  # drops "none" without a reject class
    tr_fit = tr_ok[keep]
    if te is not None and te.size == 0:
        raise ValueError("test split is empty")
    sess = session_ids(sessions, n) if cfg.adapt != "none" else None
    views = _views(fs, cfg, sessions, cache_dir, progress)
    fs = _referenced(fs, sessions)

    out = Path(out_dir) if out_dir else None
    resolved = {"train": cfg.to_dict(), "enhancer": ecfg.to_dict() if cfg.enhance else None, "spec": fs.spec.to_dict(),
                "classes": classes, "data": fs.source, "num_train": int(tr_fit.size), "device": dev,
                "train_idx_sha": _idx_hash(tr_fit)}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        _write_config(out / "config.json", resolved)

    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % (2 ** 32))

    # -- enhancer (Section IV-C), trained without labels on the training positions ------------------
    E, elog = None, None
    x_all = fs.x
    if cfg.enhance:
        if fs.spec.kind != "spectrum":
            raise ValueError("enhance: the enhancer works on spectrograms, not range-angle images")
        pool = tr_ok
        if ecfg.transductive and unlabelled_idx is not None:
            ul = _index(unlabelled_idx, n, "unlabelled_idx")
            pool = np.union1d(tr_ok, ul[fs.usable[ul]])
        E, elog = _load_or_fit_enhancer(out, fs, pool, ecfg, cfg.seed, dev, progress)
        need = np.union1d(tr_fit, te if te is not None else np.zeros(0, np.int64))
        x_all = fs.x.copy()
        ok_need = need[fs.usable[need]]
        x_all[ok_need] = apply_enhancer(E, fs.x[ok_need], device=dev)

    # -- classifier -----------------------------------------------------------------------------
    torch.manual_seed(cfg.seed)
    model = create(cfg.model, **cfg.model_options(len(classes), fs.spec.shape)).to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    # the training rows as recorded, then as each view (the recorded row where a view is unusable)
    xs_fit, dens_fit = [x_all[tr_fit]], [fs.density[tr_fit]]
    for v in views:
        ok = v.usable[tr_fit]
        xv = x_all[tr_fit].copy()
        if ok.any():
            xv[ok] = apply_enhancer(E, v.x[tr_fit[ok]], device=dev) if E is not None else v.x[tr_fit[ok]]
        xs_fit.append(xv)
        dens_fit.append(np.where(ok, v.density[tr_fit], fs.density[tr_fit]))
    X = torch.from_numpy(np.ascontiguousarray(np.stack(xs_fit))).to(dev)  # (views, rows, C, H, T)
    # adapt="session"/"self": each training row's session mean (in its view), subtracted after any
    # augmentation (which works on the spectrograms' non-negative counts)
    M = None if sess is None else torch.from_numpy(np.stack([session_means(xv, sess[tr_fit]) for xv in xs_fit])).to(dev)
    aug = make_augmenter(cfg.augment, fs.spec.features) if cfg.augment and fs.spec.kind == "spectrum" else None
    D = torch.from_numpy(np.asarray(np.stack(dens_fit), np.float32)) if aug is not None else None
    Y = torch.tensor([cls_of[str(v)] for v in fs.labels[tr_fit]], dtype=torch.long, device=dev)
    history: list[dict[str, float]] = []
    start = 0
    ckpt = out / "checkpoint.pt" if out is not None else None
    if ckpt is not None and ckpt.exists():
        state = torch.load(ckpt, weights_only=True, map_location=dev)
        if state.get("resolved_json") != json.dumps(resolved, sort_keys=True):
            raise ValueError(f"{out}: holds a checkpoint of another configuration; use a new --out folder")
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        history = json.loads(state["history_json"])
        start = int(state["epoch"]) + 1
    t0 = time.perf_counter()
    epochs_it = range(start, cfg.epochs)
    bar = None
    if progress:
        from tqdm import tqdm

        epochs_it = bar = tqdm(epochs_it, desc=f"train {cfg.method}", unit="epoch", initial=start, total=cfg.epochs,
                               leave=False)
    nb = X.shape[1]
    for epoch in epochs_it:
        model.train()
        g = torch.Generator().manual_seed(cfg.seed * 1000003 + epoch)  # per-epoch order: resumable, deterministic
        torch.manual_seed(cfg.seed * 7919 + epoch)  # dropout masks
        perm = torch.randperm(nb, generator=g).to(dev)
        tot_loss, tot_ok = 0.0, 0
        for i in range(0, nb, cfg.batch_size):
            b = perm[i:i + cfg.batch_size]
            if b.numel() < 2 and nb > 1:  # BatchNorm needs two samples; skip a lone tail
                continue
            vb = torch.zeros_like(b)  # each row's view: as recorded, or one of the views (its own generator)
            if views:
                vb = torch.randint(len(X), (b.numel(),), generator=torch.Generator().manual_seed(
                    cfg.seed * 32452843 + epoch * 100003 + i)).to(dev)
            xb = X[vb, b]
            if aug is not None:  # its own generator: the order and dropout streams stay as without it
                xb = aug(xb, torch.Generator().manual_seed(cfg.seed * 15485863 + epoch * 100003 + i),
                         D[vb.cpu(), b.cpu()])
            if M is not None:
                xb = xb - M[vb, b]
            logits = model(xb)
            loss = F.cross_entropy(logits, Y[b], label_smoothing=cfg.label_smoothing)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            tot_loss += float(loss.detach()) * b.numel()
            tot_ok += int((logits.argmax(1) == Y[b]).sum())
        rec = {"epoch": epoch, "loss": tot_loss / nb, "acc": tot_ok / nb}
        history.append(rec)
        if bar is not None:
            bar.set_postfix(loss=f"{rec['loss']:.3f}", acc=f"{rec['acc']:.3f}")
        if ckpt is not None:
            tmp = ckpt.with_suffix(".tmp")
            torch.save({"model": model.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch,
                        "history_json": json.dumps(history), "resolved_json": json.dumps(resolved, sort_keys=True)}, tmp)
            os.replace(tmp, ckpt)
    seconds = time.perf_counter() - t0
    model.eval()
    trained = max(cfg.epochs - start, 0)
    metrics: dict[str, Any] = {"train_seconds": seconds,
                               "train_samples_per_s": trained * nb / seconds if seconds > 0 and trained else float("nan"),
                               "num_train": int(nb), "final_train_acc": history[-1]["acc"] if history else float("nan")}
    if elog is not None:
        metrics["enhancer_seconds"] = elog.get("seconds", float("nan"))
    result = TrainResult(model=model, enhancer=E, classes=classes, spec=fs.spec, config=cfg,
                         enhancer_config=ecfg if cfg.enhance else None, history=history, metrics=metrics,
                         predictions={}, train_idx=tr_fit, data_source=fs.source, enhancer_log=elog, out_dir=out)
    if te is not None:
        ev = evaluate(result, fs, te, x=x_all, device=dev, sessions=sess, teacher=teacher)
        metrics.update({k: v for k, v in ev.items() if k != "predictions"})
        result.predictions = ev["predictions"]
    if out is not None:
        (out / "metrics.json").write_text(json.dumps(_jsonable(metrics), indent=2))
        if result.predictions:
            np.savez(out / "predictions.npz", **{k: np.asarray(v, dtype=str if v.dtype == object else v.dtype)
                                                 for k, v in result.predictions.items()})
        if cfg.adapt == "none":  # an adapted model needs session statistics the runtime does not keep
            result.save(out / "model.wvm")
    return result


@torch.no_grad()
def predict_proba(model: torch.nn.Module, x: np.ndarray, batch_size: int = 1024, device: str = "cpu") -> np.ndarray:
    model = model.to(device).eval()
    out = []
    for i in range(0, len(x), batch_size):
        xb = torch.from_numpy(np.ascontiguousarray(x[i:i + batch_size])).to(device)
        out.append(torch.softmax(model(xb), 1).cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, 0), np.float32)


def decide(prob: np.ndarray, usable: np.ndarray, classes: Sequence[str], threshold: float) -> np.ndarray:
    """Label strings: argmax class, or ``"none"`` when unusable or below the confidence threshold."""
    pred = np.full(len(prob), NONE, dtype=object)
    if len(prob):
        k = prob.argmax(1)
        ok = usable & (prob.max(1) >= threshold)
        pred[ok] = np.asarray(classes, dtype=object)[k[ok]]
    return pred


def evaluate(result: TrainResult, data, idx, *, x: np.ndarray | None = None, device: str | None = "auto",
             group_by: Sequence[str] = ("position",), sessions=None, teacher: np.ndarray | None = None) -> dict[str, Any]:
    """Accuracy of ``result`` on rows ``idx`` of ``data`` (a FeatureSet featurised with
    ``result.spec``): ``accuracy``, ``per_<column>`` accuracy dicts, ``reject_rate`` (fraction of
    reject samples answered ``"none"``), ``gesture_accuracy`` and ``predictions`` arrays.

    ``x`` overrides the inputs (already enhanced, and referenced where the spec's ``snr_reference`` asks);
    otherwise the enhancer and the referencing are applied here.
    Unusable rows are predicted ``"none"`` (wrong for a gesture, right for a reject motion).
    With ``adapt="session"`` the rows of each session in ``idx`` are centred on their own mean and
    classified with BatchNorm statistics re-estimated on them (``sessions``: one id per row of ``data``);
    ``adapt="self"`` classifies each session with a copy self-trained on it (:func:`~waveman.train.adapt.self_train`),
    ``adapt="self-pooled"`` with one copy self-trained on all of them (:func:`~waveman.train.adapt.self_train_pooled`);
    both use :data:`~waveman.train.adapt.SELF_TRAIN_ANCHORS` centred training rows as the labelled anchors.
    ``adapt="co-pooled"`` is ``"self-pooled"`` with pseudo-labels from the product of the model's answers
    and ``teacher`` (required): another model's probabilities for the rows ``idx``, columns in the order of
    ``result.classes``; a row the teacher could not use (all zeros) is labelled by the model alone.
    With ``propagate_k``, the adapted answers of every session are then smoothed over the session's
    nearest neighbours (:func:`~waveman.train.adapt.propagate`, on the centred inputs the model read).
    """
    fs = data if isinstance(data, FeatureSet) else extract_features(data, result.spec)
    if x is None:  # fit passes inputs it has referenced already
        fs = _referenced(fs, sessions)
    dev = resolve_device(device)
    idx = _index(idx, len(fs), "idx")
    if idx.size == 0:
        raise ValueError("evaluate: empty index")
    xs = (x if x is not None else fs.x)[idx]
    usable = fs.usable[idx]
    if x is None and result.enhancer is not None and usable.any():
        xs = xs.copy()
        xs[usable] = apply_enhancer(result.enhancer, xs[usable], device=dev)
    prob = np.zeros((len(idx), len(result.classes)), np.float32)
    cfg = result.config
    if (cfg.adapt == "co-pooled") != (teacher is not None):
        raise ValueError("evaluate: a teacher's probabilities go with adapt='co-pooled', and it needs them")
    if teacher is not None:
        teacher = np.asarray(teacher, np.float64)
        if teacher.shape != prob.shape:
            raise ValueError(f"evaluate: teacher has shape {teacher.shape}, expected {prob.shape} (rows, classes)")
        teacher = np.where(teacher.sum(1, keepdims=True) > 0, teacher, 1.0)
    if cfg.adapt != "none":
        sess_all = session_ids(sessions, len(fs))
        sess = sess_all[idx]
        xs = centre_sessions(xs, sess, usable)
        names = np.unique(sess[usable])
        if cfg.adapt in SELF_TRAINING_MODES:
            ax, ay = _anchors(result, fs, x, sess_all, dev)
            tune = dict(lr=cfg.lr * SELF_TRAIN_LR_SCALE, batch_size=cfg.batch_size,
                        label_smoothing=cfg.label_smoothing, keep=cfg.self_train_keep,
                        epochs=cfg.self_train_epochs, device=dev)
        if cfg.adapt in ("self-pooled", "co-pooled"):
            pooled = self_train_pooled(result.model, [xs[usable & (sess == s)] for s in names], ax, ay,
                                       seed=cfg.seed, **tune,
                                       priors=None if teacher is None else [teacher[usable & (sess == s)] for s in names])
        for s in names:
            rows = usable & (sess == s)
            if cfg.adapt in ("self-pooled", "co-pooled"):
                m = adapt_batchnorm(pooled, xs[rows], device=dev)
            elif cfg.adapt == "self":
                m = self_train(result.model, xs[rows], ax, ay, seed=session_seed(cfg.seed, s), **tune)
            else:
                m = adapt_batchnorm(result.model, xs[rows], device=dev)
            prob[rows] = predict_proba(m, xs[rows], device=dev)
        if cfg.propagate_k and usable.any():
            prob[usable] = propagate(prob[usable], xs[usable], sess[usable], cfg.propagate_k, cfg.propagate_alpha)
    elif usable.any():
        prob[usable] = predict_proba(result.model, xs[usable], device=dev)
    pred = decide(prob, usable, result.classes, result.config.confidence_threshold)
    true = np.asarray([str(v) for v in fs.labels[idx]], dtype=object)
    correct = pred == true
    rej = is_reject(true)
    out: dict[str, Any] = {"accuracy": float(correct.mean()), "num": int(idx.size),
                           "usable_fraction": float(usable.mean())}
    out["gesture_accuracy"] = float(correct[~rej].mean()) if (~rej).any() else float("nan")
    out["reject_rate"] = float((pred[rej] == NONE).mean()) if rej.any() else float("nan")
    for col in group_by:
        if col in fs.meta:
            vals = np.asarray([str(v) for v in fs.meta[col][idx]])
            out[f"per_{col}"] = {str(v): float(correct[(vals == v) & ~rej].mean()) for v in sorted(set(vals[~rej]))}
    out["predictions"] = {"index": idx, "true": true, "pred": pred, "prob": prob, "usable": usable}
    return out


def _anchors(result: TrainResult, fs: FeatureSet, x: np.ndarray | None, sessions: np.ndarray,
             dev: str) -> tuple[np.ndarray, np.ndarray]:
    """The labelled rows self-training mixes in: up to SELF_TRAIN_ANCHORS of the training rows (a fixed
    draw per seed), enhanced and centred on their sessions exactly as in training."""
    tr = np.asarray(result.train_idx, np.int64)
    if x is None:
        xt = fs.x[tr].copy()
        if result.enhancer is not None:
            xt = apply_enhancer(result.enhancer, xt, device=dev)
    else:
        xt = x[tr]
    xt = centre_sessions(xt, sessions[tr])
    pick = np.sort(np.random.default_rng(result.config.seed).permutation(len(tr))[:SELF_TRAIN_ANCHORS])
    cls_of = {c: i for i, c in enumerate(result.classes)}
    return xt[pick], np.array([cls_of[str(v)] for v in fs.labels[tr[pick]]], np.int64)


def _load_or_fit_enhancer(out: Path | None, fs: FeatureSet, pool: np.ndarray, ecfg: EnhancerConfig, seed: int,
                          dev: str, progress: bool):
    from ..models.enhancer import Enhancer

    path = out / "enhancer.pt" if out is not None else None
    tag = json.dumps({"enhancer": ecfg.to_dict(), "pool": _idx_hash(pool), "seed": seed}, sort_keys=True)
    if path is not None and path.exists():
        state = torch.load(path, weights_only=True, map_location=dev)
        if state.get("tag") == tag:
            E = Enhancer(fs.x.shape[1], **ecfg.generator_kwargs()).to(dev)
            E.load_state_dict(state["state"])
            return E.eval(), json.loads(state["log_json"])
    E, log = fit_enhancer(fs.x[pool], fs.density[pool], ecfg, seed=seed, device=dev, progress=progress)
    if path is not None:
        torch.save({"state": E.state_dict(), "tag": tag, "log_json": json.dumps(log)}, path)
    return E, log


def _idx_hash(idx: np.ndarray) -> str:
    import hashlib

    return hashlib.sha256(np.asarray(idx, np.int64).tobytes()).hexdigest()[:16]


def _write_config(path: Path, resolved: dict[str, Any]) -> None:
    path.write_text(json.dumps(_jsonable(resolved), indent=2, sort_keys=True))


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v
