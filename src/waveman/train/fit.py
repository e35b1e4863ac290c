"""Training a recognition model (Section IV-D-2: Adam, lr 1e-3, batch 64, 70 epochs).

The Python entry point the evaluation protocols call per configuration::

    feats = extract_features(ds, method("ours").spec())       # once per dataset and input
    res = fit(feats, train_idx, method="ours", test_idx=test_idx, seed=0)
    res.metrics["accuracy"], res.predictions["pred"]            # saved-prediction arrays
    res.save("runs/x/model.wvm")                                 # a one-file bundle

``method`` is any registered method (:mod:`waveman.methods`): ``ours``, ``baseline``, the Table III
ablation rows and the Table IV baselines; ``attention``, ``enhance`` and ``align_method`` override
a method's own.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ..features.farther import farther_features
from ..features.featurize import FeatureSet, extract_features
from ..io.dataset import Dataset, open_dataset
from ..labels import GESTURES, NONE
from ..methods import METHODS
from ..models.enhancer import Enhancer
from ..models.registry import create
from ..pipeline import Pipeline
from ..progress import bar as progress_bar
from .adapt import ONLINE_ANCHORS, reference_features, session_ids, session_means
from .augment import make_augmenter
from .config import TrainConfig, schedule
from .enhancer import EnhancerConfig, apply_enhancer, fit_enhancer, split_domains
from .predict import evaluate, index_rows, resolve_device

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
    #: ``adapt="online"``: the training statistics a served session starts from (Pipeline's session_prior)
    session_prior: dict[str, np.ndarray] | None = None

    def pipeline(self) -> Pipeline:
        if self.config.adapt not in ("none", "online"):
            raise ValueError(f"train.adapt={self.config.adapt!r}: the model is adapted to the whole test set at "
                             "once, which the runtime cannot do; train with adapt 'online' for a served bundle")
        return Pipeline(spec=self.spec, model=self.model, classes=self.classes, enhancer=self.enhancer,
                        model_name=self.config.model, model_kwargs=self.config.model_options(
                            len(self.classes), self.spec.shape),
                        enhancer_kwargs=self.enhancer_config.generator_kwargs() if self.enhancer is not None else None,
                        confidence_threshold=self.config.confidence_threshold,
                        metadata=self.bundle_metadata(), session_prior=self.session_prior)

    def bundle_metadata(self) -> dict[str, Any]:
        return {"train": self.config.to_dict(),
                "enhancer": self.enhancer_config.to_dict() if self.enhancer_config else None,
                "data": self.data_source, "radar": self.data_source.get("radar"), "seed": self.config.seed,
                "git_revision": git_revision(),
                "metrics": {k: v for k, v in self.metrics.items() if isinstance(v, (int, float, str, dict))},
                "num_train": int(len(self.train_idx))}

    def save(self, path: str | Path) -> Path:
        return self.pipeline().save(path)


def git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, check=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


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


def fit(data, train_idx=None, *, method: str = "ours", test_idx=None, seed: int = 0, epochs: int | None = None,
        preset: str = "paper", attention: str | None = None, enhance: bool | None = None,
        align_method: str | None = None, labels: Sequence[str] | None = None, device: str | None = "auto",
        out_dir: str | Path | None = None, progress: bool = True, num_threads: int | None = 2,
        train_config: TrainConfig | None = None, enhancer_config: EnhancerConfig | None = None,
        dataset=None, cache_dir: str | Path | None = None, sessions=None, teacher=None,
        anchors: int = ONLINE_ANCHORS) -> TrainResult:
    """Train one model and, if ``test_idx`` is given, evaluate it on those rows.

    ``data``: a :class:`FeatureSet` (preferred: featurise once, train many), a Dataset or a path
    (featurised here with the method's spec), or ``{"x": (N,C,H,T), "labels": [...]}``.
    ``train_idx`` defaults to every row. With ``out_dir``: config.json, a checkpoint per epoch
    (an interrupted run resumes from it), enhancer.pt, metrics.json, predictions.npz, model.wvm.
    ``sessions`` (one id per row; needed with an ``adapt`` mode, and for features with
    ``snr_reference="session"``): see :mod:`waveman.train.adapt`.
    ``teacher`` (``adapt="co-pooled"``): another model's probabilities for the rows ``test_idx``, see :func:`evaluate`.
    ``anchors`` (``adapt="online"``): the labelled training rows the bundle keeps for the runtime's
    self-training; it does not change the model, so a finished run given another count only re-draws them.
    ``dataset`` (with the enhancer): the Dataset or file the features were made from; the enhancer's
    sparse domain is made from the raw clouds of training rows (:mod:`waveman.features.farther`), and
    only those rows are read. Default: ``data`` when it is one, else the file named by the features'
    source (checked against its sha256).
    Raises ValueError before any training for an empty split, a single class, a class without
    training samples, features whose shape does not match the method's input, or missing sessions.
    """
    p = schedule(preset)
    # Explicit arguments override the preset; an argument left at None keeps the preset's value.
    explicit = {k: v for k, v in dict(epochs=epochs, seed=seed, attention=attention, enhance=enhance,
                                      align_method=align_method).items() if v is not None}
    cfg = train_config or TrainConfig.for_method(method, **{**p["train"], **explicit})
    ecfg = enhancer_config or replace(EnhancerConfig(), **p["enhancer"])
    spec = METHODS[cfg.method].spec(cfg.align_method)
    dev = resolve_device(device)
    if num_threads:
        torch.set_num_threads(int(num_threads))

    fs = _as_featureset(data, spec, cache_dir, progress)
    _check_features(fs, spec, cfg.model)
    n = len(fs)
    tr = index_rows(np.arange(n) if train_idx is None else train_idx, n, "train_idx")
    te = index_rows(test_idx, n, "test_idx") if test_idx is not None else None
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
    raw_fs, fs = fs, reference_features(fs, sessions)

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
        raw = _raw_source(dataset if dataset is not None or isinstance(data, (FeatureSet, dict)) else data, fs)
        E, elog = _load_or_fit_enhancer(out, fs, raw, tr_ok, ecfg, cfg.seed, dev, progress)
        need = np.union1d(tr_fit, te if te is not None else np.zeros(0, np.int64))
        x_all = fs.x.copy()
        ok_need = need[fs.usable[need]]
        x_all[ok_need] = apply_enhancer(E, fs.x[ok_need], device=dev)

    # -- classifier -----------------------------------------------------------------------------
    torch.manual_seed(cfg.seed)
    model = create(cfg.model, **cfg.model_options(len(classes), fs.spec.shape)).to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    X = torch.from_numpy(np.ascontiguousarray(x_all[tr_fit])).to(dev)
    # with an adapt mode: each training row's session mean, subtracted after any augmentation (which
    # works on the spectrograms' non-negative counts)
    M = None if sess is None else torch.from_numpy(session_means(x_all[tr_fit], sess[tr_fit])).to(dev)
    aug = make_augmenter(cfg.augment, fs.spec.features) if cfg.augment and fs.spec.kind == "spectrum" else None
    D = torch.from_numpy(np.asarray(fs.density[tr_fit], np.float32)) if aug is not None else None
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
        epochs_it = bar = progress_bar(epochs_it, True, desc=f"train {cfg.method}", unit="epoch", initial=start, total=cfg.epochs,
                               leave=False)
    nb = X.shape[0]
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
            xb = X[b]
            if aug is not None:  # its own generator: the order and dropout streams stay as without it
                xb = aug(xb, torch.Generator().manual_seed(cfg.seed * 15485863 + epoch * 100003 + i), D[b.cpu()])
            if M is not None:
                xb = xb - M[b]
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
                         predictions={}, train_idx=tr_fit, data_source=fs.source, enhancer_log=elog, out_dir=out,
                         session_prior=_session_prior(raw_fs, x_all, tr_fit, sess, Y.cpu().numpy(), len(classes),
                                                      cfg.seed, anchors) if cfg.adapt == "online" else None)
    if te is not None:
        ev = evaluate(result, fs, te, x=x_all, device=dev, sessions=sess, teacher=teacher)
        metrics.update({k: v for k, v in ev.items() if k != "predictions"})
        result.predictions = ev["predictions"]
    if out is not None:
        (out / "metrics.json").write_text(json.dumps(_jsonable(metrics), indent=2))
        if result.predictions:
            np.savez(out / "predictions.npz", **{k: np.asarray(v, dtype=str if v.dtype == object else v.dtype)
                                                 for k, v in result.predictions.items()})
        if cfg.adapt in ("none", "online"):  # the offline modes adapt to the whole test set, not servable
            result.save(out / "model.wvm")
    return result


def _session_prior(raw: FeatureSet, x: np.ndarray, rows: np.ndarray, sessions: np.ndarray,
                   y: np.ndarray, num_classes: int, seed: int = 0,
                   anchors: int = ONLINE_ANCHORS) -> dict[str, np.ndarray]:
    """The training statistics a served session starts from (:class:`waveman.features.session.RunningSession`):
    the mean input of ``rows`` as the model reads it (``x``, referenced); with a session-referenced SNR
    channel, the mean per-row SNR histogram of the raw inputs; the class templates, the mean
    session-centred input of each class ``y`` (zeros for a class without rows); and the anchors of the
    runtime's self-training, ``anchors`` session-centred rows and their classes (a fixed draw per
    ``seed``, the first rows of the same draw for fewer; float16, as the bundle keeps them)."""
    f = raw.spec.features
    st = raw.spec.kind == "spectrum" and f.snr_reference != "none"
    hist = raw.x[rows, f.channels.index("ST")].sum(axis=2, dtype=np.float64).mean(0) if st else None
    centred = x[rows] - session_means(x[rows], sessions[rows])
    templates = np.zeros((num_classes, *x.shape[1:]), np.float32)
    for c in range(num_classes):
        if (y == c).any():
            templates[c] = centred[y == c].mean(axis=0, dtype=np.float64)
    prior = {"mean_input": x[rows].mean(axis=0, dtype=np.float64).astype(np.float32), "snr_histogram": hist,
             "class_means": templates}
    if anchors > 0:  # none: the bundle is served without self-training
        pick = np.sort(np.random.default_rng(seed).permutation(len(rows))[:anchors])
        prior.update(anchor_inputs=centred[pick].astype(np.float16), anchor_labels=np.asarray(y, np.int64)[pick])
    return prior


def _raw_source(dataset, fs: FeatureSet):
    """Where the enhancer reads the raw clouds of training rows: ``dataset`` (a Dataset, a path, or
    any ``[i] -> sample`` of ``len(fs)`` rows), else the file of ``fs.source``; a file must be the
    one the features were made from (same sha256)."""
    if dataset is None:
        path = fs.source.get("path")
        if not path or not Path(path).is_file():
            raise ValueError("enhance: the enhancer's sparse domain is made from the raw clouds of the training "
                             "rows; pass dataset= (the Dataset or file the features were made from)")
        dataset = path
    ds = open_dataset(dataset, in_memory=False) if isinstance(dataset, (str, Path)) else dataset
    if len(ds) != len(fs):
        raise ValueError(f"enhance: dataset has {len(ds)} rows, the features {len(fs)}; pass the dataset they "
                         "were made from")
    sha = fs.source.get("sha256")
    if sha and isinstance(ds, Dataset) and ds.sha256() != sha:
        raise ValueError(f"enhance: {ds.path} is not the dataset the features were made from (sha256 differs)")
    return ds


def _load_or_fit_enhancer(out: Path | None, fs: FeatureSet, raw, pool: np.ndarray, ecfg: EnhancerConfig, seed: int,
                          dev: str, progress: bool):
    """The enhancer of ``out/enhancer.pt`` when made with these settings, else trained: ``pool`` split
    into near rows (dense, as recorded) and far rows (sparse, attenuated copies read from ``raw``)."""
    path = out / "enhancer.pt" if out is not None else None
    tag = json.dumps({"enhancer": ecfg.to_dict(), "pool": _idx_hash(pool), "seed": seed}, sort_keys=True)
    if path is not None and path.exists():
        state = torch.load(path, weights_only=True, map_location=dev)
        if state.get("tag") == tag:
            E = Enhancer(fs.x.shape[1], **ecfg.generator_kwargs()).to(dev)
            E.load_state_dict(state["state"])
            return E.eval(), json.loads(state["log_json"])
    near, far_rows = split_domains(pool, ecfg.far_fraction, seed)
    far = farther_features(raw, far_rows, fs.spec, ecfg.far_range_ratio, seed)
    if far.usable.sum() < 2:
        raise ValueError(f"enhancer: only {int(far.usable.sum())} of {len(far)} farther views of training rows are "
                         "usable; lower enhancer.far_range_ratio or train without the enhancer")
    E, log = fit_enhancer(fs.x[near], far.x[far.usable], ecfg, seed=seed, device=dev, progress=progress)
    log["far"] = {"rows": int(len(far)), "usable": int(far.usable.sum()),
                  "density_near": float(np.nanmean(fs.density[near])), "density_far": float(np.nanmean(far.density[far.usable])),
                  "range_m": float(np.nanmedian(far.range_m)), "farther_m": float(np.nanmedian(far.farther_m))}
    if path is not None:
        torch.save({"state": E.state_dict(), "tag": tag, "log_json": json.dumps(log)}, path)
    return E, log


def _idx_hash(idx: np.ndarray) -> str:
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
