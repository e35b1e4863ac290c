"""The jobs of a cross-distance run (one method and seed each) and their saved answers.

A job trains one model with :func:`waveman.train.fit.fit` on the run's cached features and saves
``predictions.npz``, then ``result.json`` (written last, so a job without it is not finished). A
co-trained job (``adapt="co-pooled"``) reads its teacher's saved answers: the raw ``baseline`` of
the same seed, which therefore runs first.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ...features.featurize import extract_features
from ...io.dataset import open_dataset
from ...methods import method, mhomeges_spec
from ...train.config import AUGMENT, TrainConfig, schedule, schedule_enhancer, schedule_epochs
from ...train.fit import fit
from ..config import CrossDistanceConfig
from .data import sessions, splits
from .scoring import score

def train_options(cfg: CrossDistanceConfig, name: str) -> dict[str, Any]:
    """The TrainConfig fields the resolved ``cfg`` sets for method ``name`` on top of the schedule."""
    aligned = method(name).aligned
    opts: dict[str, Any] = {}
    if cfg.training == "augmented" and aligned:
        opts["augment"] = {**AUGMENT, **({"keep": list(cfg.augment_keep)} if cfg.augment_keep else {})}
    if cfg.adapt == "co-pooled":  # the raw pipeline is the teacher: it self-trains on its own answers
        opts["adapt"] = "co-pooled" if aligned else "self-pooled"
    elif cfg.adapt != "none":
        opts["adapt"] = cfg.adapt
    for k in ("self_train_keep", "self_train_epochs"):
        if getattr(cfg, k) is not None:
            opts[k] = getattr(cfg, k)
    if cfg.propagate:
        opts["propagate_k"] = cfg.propagate
    return opts


def train_config(cfg: CrossDistanceConfig, name: str, seed: int) -> TrainConfig:
    """The resolved TrainConfig of the job of method ``name`` and ``seed``."""
    base = {**schedule(cfg.preset)["train"], "epochs": schedule_epochs(cfg.preset, cfg.epochs), "seed": seed}
    return TrainConfig.for_method(name, **{**base, **train_options(cfg, name)})


def job_dir(out: Path, name: str, seed: int) -> Path:
    return out / "jobs" / f"{name}__s{seed}"


def plan(cfg: CrossDistanceConfig, out: Path, dataset_sha: str) -> list[dict[str, Any]]:
    """The jobs still to run, teachers first; a job whose ``result.json`` holds the same settings is done."""
    todo = []
    for name in cfg.methods:
        spec = mhomeges_spec(name, cfg.aligned_channels)
        co = train_options(cfg, name).get("adapt") == "co-pooled"
        for seed in range(cfg.seeds):
            jd = job_dir(out, name, seed)
            want = {"spec": spec.key(), "train": train_config(cfg, name, seed).to_dict(), "dataset": dataset_sha,
                    "holdout_users": list(cfg.holdout_users), "enhancer_iterations": cfg.enhancer_iterations,
                    **({"teacher": f"baseline__s{seed}"} if co else {})}
            rfile = jd / "result.json"
            if rfile.exists() and json.loads(rfile.read_text()).get("settings") == want:
                continue  # finished with these settings; otherwise made with other ones: redo
            todo.append({"method": name, "seed": seed, "dir": str(jd), "settings": want,
                         "teacher": str(job_dir(out, "baseline", seed)) if co else None})
    return todo


def fit_job(job: dict[str, Any], ctx: dict[str, Any]) -> str:
    """Train and test one job and save it in its folder (module docstring). A top-level function of
    plain arguments, so a process pool runs it; the features come from the run's cache."""
    cfg = CrossDistanceConfig(**ctx["config"])
    name, seed = job["method"], job["seed"]
    ds = open_dataset(ctx["dataset"])
    fs = extract_features(ds, mhomeges_spec(name, cfg.aligned_channels), cache_dir=ctx["features"], progress=False)
    tr, te = splits(ds.meta, cfg.train_distances, cfg.test_distances, cfg.holdout_users)
    teacher = None
    if job["teacher"] is not None:  # the baseline's answers of this seed
        with np.load(Path(job["teacher"]) / "predictions.npz") as z:
            if not np.array_equal(z["index"], te) or list(z["classes"]) != ctx["labels"]:
                raise ValueError("co-pooled: the baseline's saved predictions are not of this split")
            teacher = z["prob"]
    jd = Path(job["dir"])
    jd.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = fit(fs, tr, method=name, test_idx=te, seed=seed, preset=cfg.preset, progress=ctx["progress"],
              num_threads=ctx["num_threads"], device="cpu", labels=ctx["labels"],
              enhancer_config=schedule_enhancer(cfg.preset, cfg.enhancer_iterations),
              train_config=train_config(cfg, name, seed), sessions=sessions(ds.meta), teacher=teacher,
              cache_dir=ctx["features"])
    p = res.predictions
    np.savez(jd / "predictions.npz", index=p["index"], true=np.asarray(p["true"]).astype(str),
             pred=np.asarray(p["pred"]).astype(str), prob=p["prob"], usable=p["usable"],
             train_idx=tr, classes=np.asarray(res.classes, dtype=str))
    with np.load(jd / "predictions.npz") as z:
        sc = score(ds.meta, {k: z[k] for k in ("index", "true", "pred")}, z["train_idx"],
                   cfg.train_distances, cfg.test_distances)
    sc["seconds"] = time.perf_counter() - t0
    sc["usable_fraction"] = float(np.mean(fs.usable[te]))
    sc["settings"] = job["settings"]
    tmp = jd / ".result.json.tmp"
    tmp.write_text(json.dumps(sc, indent=1))
    tmp.replace(jd / "result.json")
    return str(jd)


def answers(job: str | Path) -> dict[str, np.ndarray]:
    """The saved answers of one job folder: the arrays of ``predictions.npz`` (``index``, ``true``,
    ``pred``, ``prob``, ``usable``, ``classes``, ``train_idx``)."""
    with np.load(Path(job) / "predictions.npz") as z:
        return {k: z[k] for k in z.files}


def fuse(jobs: Sequence[str | Path]) -> dict[str, np.ndarray]:
    """Late fusion of the saved predictions of models tested on the same rows: the answer is the class
    with the largest product of the models' probabilities (sum of log-probabilities). A row unusable
    for one model (zero probabilities) is left to the others; a row unusable for all keeps the first
    model's answer."""
    zs = [answers(j) for j in jobs]
    ref = zs[0]
    for z in zs[1:]:
        if not (np.array_equal(z["index"], ref["index"]) and np.array_equal(z["classes"], ref["classes"])):
            raise ValueError(f"fuse: {list(jobs)} were not tested on the same rows and classes")
    logp = sum(np.log(np.clip(z["prob"], 1e-6, None)) * z["usable"][:, None] for z in zs)
    any_usable = np.any([z["usable"] for z in zs], axis=0)
    pred = np.where(any_usable, ref["classes"][np.argmax(logp, axis=1)], ref["pred"])
    prob = np.exp(logp - logp.max(1, keepdims=True))
    return {"index": ref["index"], "true": ref["true"], "pred": pred, "prob": prob / prob.sum(1, keepdims=True),
            "usable": any_usable, "classes": ref["classes"]}


def fusion_pairs(methods: Sequence[str]) -> list[tuple[str, str]]:
    """(aligned method, ``baseline``) pairs a run fuses: every aligned method of the run, with the raw
    pipeline when the run has it."""
    if "baseline" not in methods:
        return []
    return [(m, "baseline") for m in methods if method(m).aligned]
