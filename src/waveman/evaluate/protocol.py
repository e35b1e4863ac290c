"""The paper's cross-position protocol (Section V) as a list of independent training jobs.

A :class:`Job` is (training positions, method variant, seed). Every job trains one model with
:func:`waveman.train.classifier.fit` on the gesture samples of its training positions (all but
the held-out repetitions, see :func:`split_rows`) plus half of the reject motions, predicts every
test row, and saves the predictions; its :class:`JobResult` is *computed from the saved
predictions*, so a report can always be re-derived from the files.

Jobs of Tables I/II, III and IV that are the same experiment (e.g. Table III's "Baseline (Raw
Only)" is Table I's baseline at {P1,P3,P5}) are deduplicated: one job, reused by every table.

Executors: ``local`` (a process pool on this machine) and ``ray`` (the same function as Ray
tasks; optional ``waveman[ray]``). Each job runs with one torch thread and its own seeds, so the
result of a job does not depend on the executor or on which jobs run beside it. Finished jobs
leave ``jobs/<key>/result.json`` (written last, atomically) and are not run again.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..labels import NONE

POSITIONS: tuple[str, ...] = ("P1", "P2", "P3", "P4", "P5", "P6")
FREE = "free"

#: Table I/II training sets (the paper's caption of Table I).
TRAIN_SETS: tuple[tuple[str, ...], ...] = (
    ("P1",), ("P1", "P3"), ("P1", "P3", "P5"), ("P1", "P3", "P5", "P6"), ("P1", "P3", "P4", "P5", "P6"), POSITIONS)
#: Table III / IV training set.
THREE: tuple[str, ...] = ("P1", "P3", "P5")

#: Method variants: name -> fit() arguments. ``ours``/``baseline`` are Table I's O and B.
VARIANTS: dict[str, dict[str, Any]] = {
    "ours": {"method": "ours"},
    "baseline": {"method": "baseline"},
    # Table III ablation rows (baseline = raw only, ours = full)
    "alignment": {"method": "ours", "attention": "none", "enhance": False},
    "alignment+enhancement": {"method": "ours", "attention": "none", "enhance": True},
    "attention": {"method": "baseline", "attention": "dbca"},
    # Table IV reproduced methods
    "ts-drspa": {"method": "ts-drspa"},
    "di-gesture": {"method": "di-gesture"},
    "shufflenet-traj": {"method": "shufflenet-traj"},
    "5d-dcn": {"method": "5d-dcn"},
}

#: Table III rows in the paper's order: (row label, variant).
ABLATION_ROWS: tuple[tuple[str, str], ...] = (
    ("Baseline (Raw Only)", "baseline"), ("w/ Alignment", "alignment"),
    ("w/ Alignment+Enh.", "alignment+enhancement"), ("w/ Attention Only", "attention"),
    ("Full Ours (A+E+Attn)", "ours"))
#: Table IV rows: (row label, variant).
COMPARISON_ROWS: tuple[tuple[str, str], ...] = (
    ("TS-DRSPA", "ts-drspa"), ("DI-Gesture", "di-gesture"), ("ShuffleNet-Traj", "shufflenet-traj"),
    ("5D-DCN", "5d-dcn"), ("Ours-Basic", "baseline"), ("Ours", "ours"))

#: Every ``test_fold``-th repetition at a training position is held out to measure seen accuracy.
TEST_FOLD = 5


@dataclass(frozen=True)
class Job:
    """One training run of the protocol."""

    train: tuple[str, ...]
    variant: str
    seed: int

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"job variant {self.variant!r} is not one of {list(VARIANTS)}")

    @property
    def key(self) -> str:
        return f"{'-'.join(self.train)}__{self.variant}__s{self.seed}"

    def fit_kwargs(self) -> dict[str, Any]:
        return dict(VARIANTS[self.variant])


@dataclass
class JobResult:
    """Scores of one job, computed from its saved predictions."""

    job: Job
    per_position: dict[str, float]
    seen_mean: float
    unseen_mean: float
    random_mean: float
    reject_rate: float
    seconds: float
    confusion: dict[str, Any] = field(default_factory=dict)
    #: unseen-position gestures answered ``none`` (the reject class), and the unseen-position mean
    #: when the answer is the most probable *gesture* (``none`` left out): how much of a drop at
    #: unseen positions is the model declining to answer rather than confusing gestures
    unseen_none_rate: float = float("nan")
    unseen_mean_gesture_only: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["job"] = {"train": list(self.job.train), "variant": self.job.variant, "seed": self.job.seed,
                    "key": self.job.key}
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "JobResult":
        j = d["job"]
        nan = float("nan")
        return cls(job=Job(tuple(j["train"]), j["variant"], int(j["seed"])), per_position=d["per_position"],
                   seen_mean=d["seen_mean"], unseen_mean=d["unseen_mean"], random_mean=d["random_mean"],
                   reject_rate=d["reject_rate"], seconds=d["seconds"], confusion=d.get("confusion", {}),
                   unseen_none_rate=d.get("unseen_none_rate", nan),
                   unseen_mean_gesture_only=d.get("unseen_mean_gesture_only", nan))


def job_list(seeds: Sequence[int], tables: Iterable[str] = ("cross_position", "ablation", "comparison")) -> list[Job]:
    """The deduplicated jobs of the chosen tables, in a stable order."""
    tables = list(tables)
    for t in tables:
        if t not in ("cross_position", "ablation", "comparison"):
            raise ValueError(f"table {t!r} is not one of cross_position, ablation, comparison")
    jobs: list[Job] = []
    for s in seeds:
        if "cross_position" in tables:
            jobs += [Job(tuple(tr), v, int(s)) for tr in TRAIN_SETS for v in ("baseline", "ours")]
        if "ablation" in tables:
            jobs += [Job(THREE, v, int(s)) for _, v in ABLATION_ROWS]
        if "comparison" in tables:
            jobs += [Job(THREE, v, int(s)) for _, v in COMPARISON_ROWS]
    seen: set[str] = set()
    out = []
    for j in jobs:
        if j.key not in seen:
            seen.add(j.key)
            out.append(j)
    return out


# -- data splits -----------------------------------------------------------------------------------

def check_dataset(meta: dict[str, np.ndarray], positions: Sequence[str] = POSITIONS) -> None:
    """Fail before any training when the dataset cannot run the protocol."""
    for col in ("position", "label", "kind", "repetition"):
        if col not in meta:
            raise ValueError(f"dataset: no meta column {col!r}; the cross-position protocol needs it")
    gest = np.asarray(meta["kind"]) == "gesture"
    have = set(np.asarray(meta["position"])[gest].tolist())
    missing = [p for p in positions if p not in have]
    if missing:
        raise ValueError(f"dataset: no gesture samples at position(s) {missing}; it has {sorted(have)}")
    labels = np.asarray(meta["label"])
    for p in positions:
        at = gest & (np.asarray(meta["position"]) == p)
        if len(set(labels[at].tolist())) < 2:
            raise ValueError(f"dataset: position {p} holds fewer than two gesture classes")


def split_rows(meta: dict[str, np.ndarray], train: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """(train rows, test rows) of one job.

    Train: gesture samples at the training positions whose repetition is not a multiple of
    :data:`TEST_FOLD`, plus the reject motions of even rank. Test: every other gesture sample at
    P1-P6 (held-out repetitions at training positions measure the seen accuracy), every
    free-position sample, and the reject motions of odd rank. The split does not depend on the
    seed, so seeds differ only by the model's initialisation and batch order.
    """
    pos = np.asarray(meta["position"])
    kind = np.asarray(meta["kind"])
    rep = np.asarray(meta["repetition"]).astype(np.int64)
    gest = kind == "gesture"
    at_train = gest & np.isin(pos, list(train))
    held = rep % TEST_FOLD == 0
    reject = np.flatnonzero(kind == "reject")
    rej_train = np.zeros(len(pos), bool)
    rej_train[reject[0::2]] = True
    rej_test = np.zeros(len(pos), bool)
    rej_test[reject[1::2]] = True
    tr = np.flatnonzero((at_train & ~held) | rej_train)
    te = np.flatnonzero((gest & np.isin(pos, list(POSITIONS)) & ~(at_train & ~held)) | (gest & (pos == FREE)) | rej_test)
    return tr, te


def score(job: Job, meta: dict[str, np.ndarray], pred: dict[str, np.ndarray], seconds: float = float("nan")) -> JobResult:
    """Accuracies of a job from its saved predictions (``index``, ``true``, ``pred`` arrays; with
    ``prob`` and ``classes`` also the gesture-only unseen mean)."""
    idx = np.asarray(pred["index"], np.int64)
    true = np.asarray(pred["true"]).astype(str)
    guess = np.asarray(pred["pred"]).astype(str)
    pos = np.asarray(meta["position"])[idx].astype(str)
    kind = np.asarray(meta["kind"])[idx].astype(str)
    ok = true == guess
    gest = kind == "gesture"
    per = {p: float(ok[gest & (pos == p)].mean()) for p in POSITIONS if (gest & (pos == p)).any()}
    seen = [per[p] for p in job.train if p in per]
    unseen = [per[p] for p in POSITIONS if p not in job.train and p in per]
    free = gest & (pos == FREE)
    rej = kind == "reject"
    classes = sorted(set(true[gest].tolist()) | set(guess.tolist()))
    conf = np.zeros((len(classes), len(classes)), int)
    ci = {c: i for i, c in enumerate(classes)}
    unseen_rows = gest & ~np.isin(pos, list(job.train)) & np.isin(pos, list(POSITIONS))
    rows = unseen_rows if unseen_rows.any() else gest
    for t, g in zip(true[rows], guess[rows]):
        conf[ci[t], ci[g]] += 1
    nan = float("nan")
    none_rate, gesture_only = nan, nan
    if unseen_rows.any():
        none_rate = float((guess[unseen_rows] == NONE).mean())
        if "prob" in pred and "classes" in pred:
            cls = np.asarray(pred["classes"]).astype(str)
            prob = np.array(pred["prob"], np.float64)
            prob[:, cls == NONE] = -np.inf
            g_only = cls[prob.argmax(1)]
            accs = [float((g_only[m] == true[m]).mean()) for p in POSITIONS
                    if p not in job.train and (m := unseen_rows & (pos == p)).any()]
            gesture_only = float(np.mean(accs))
    return JobResult(job=job, per_position=per, seen_mean=float(np.mean(seen)) if seen else nan,
                     unseen_mean=float(np.mean(unseen)) if unseen else nan,
                     random_mean=float(ok[free].mean()) if free.any() else nan,
                     reject_rate=float((guess[rej] == NONE).mean()) if rej.any() else nan, seconds=seconds,
                     confusion={"classes": classes, "matrix": conf.tolist(),
                                "rows": "unseen positions" if unseen_rows.any() else "all positions"},
                     unseen_none_rate=none_rate, unseen_mean_gesture_only=gesture_only)


# -- running jobs ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Context:
    """What every job needs, picklable (sent to worker processes and Ray tasks)."""

    dataset: str
    out_dir: str
    preset: str = "quick"
    epochs: int | None = None
    cache_dir: str | None = None
    enhancer_iterations: int | None = None


def _atomic_json(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
    os.replace(tmp, path)


def _spec(job: Job):
    from ..train.data import method_spec

    kw = job.fit_kwargs()
    return method_spec(kw["method"], kw.get("align_method"))


def settings(ctx: Context, job: Job) -> dict[str, Any]:
    """What must match for a saved job result to be reused: the dataset (by size and mtime), the
    schedule and the input spec (its key changes with any feature or alignment setting)."""
    st = os.stat(ctx.dataset)
    return {"dataset": ctx.dataset, "size": st.st_size, "mtime": int(st.st_mtime), "preset": ctx.preset,
            "epochs": ctx.epochs, "enhancer_iterations": ctx.enhancer_iterations, "spec": _spec(job).key()}


def job_dir(ctx: Context, job: Job) -> Path:
    return Path(ctx.out_dir) / "jobs" / job.key


def load_result(ctx: Context, job: Job, meta: dict[str, np.ndarray] | None = None) -> JobResult | None:
    """The finished result of ``job``, None when it must be (re)done. With the dataset's ``meta``
    the scores are recomputed from the saved predictions, so a report always follows the
    current scoring."""
    p = job_dir(ctx, job) / "result.json"
    if not p.exists():
        return None
    try:
        d = json.loads(p.read_text())
        if d.get("settings") != settings(ctx, job):
            return None  # made with another dataset or schedule: redo
        if meta is None:
            return JobResult.from_dict(d)
        with np.load(job_dir(ctx, job) / "predictions.npz") as z:
            return score(job, meta, {k: z[k] for k in z.files}, d["seconds"])
    except (ValueError, KeyError, OSError):
        return None  # a damaged result is redone


def enhancer_config(train_preset: str, iterations: int | None):
    """The enhancer settings of a training preset with ``iterations`` overridden (None: the preset's)."""
    if iterations is None:
        return None
    from dataclasses import replace

    from ..train.classifier import PRESETS
    from ..train.enhancer import EnhancerConfig

    if iterations < 1:
        raise ValueError(f"enhancer iterations must be >= 1, got {iterations}")
    return replace(EnhancerConfig(), **{**PRESETS[train_preset]["enhancer"], "iterations": int(iterations)})


def run_job(job: Job, ctx: Context) -> dict[str, Any]:
    """Train, predict, save ``predictions.npz``, score from the saved file, save ``result.json``."""
    import torch

    from ..io.dataset import open_dataset
    from ..train.classifier import fit
    from ..train.data import extract_features

    done = load_result(ctx, job)
    if done is not None:
        return done.to_dict()
    torch.set_num_threads(1)
    ds = open_dataset(ctx.dataset)
    meta = ds.meta
    tr, te = split_rows(meta, job.train)
    kw = job.fit_kwargs()
    spec = _spec(job)
    fs = extract_features(ds, spec, cache_dir=ctx.cache_dir, progress=False)
    d = job_dir(ctx, job)
    d.mkdir(parents=True, exist_ok=True)
    enh = enhancer_config(ctx.preset, ctx.enhancer_iterations)
    t0 = time.perf_counter()
    res = fit(fs, tr, test_idx=te, seed=job.seed, preset=ctx.preset, epochs=ctx.epochs, progress=False,
              num_threads=1, device="cpu", enhancer_config=enh, **kw)
    seconds = time.perf_counter() - t0
    p = res.predictions
    tmp = d / f".predictions.{os.getpid()}.npz"
    np.savez(tmp, index=p["index"], true=np.asarray(p["true"]).astype(str), pred=np.asarray(p["pred"]).astype(str),
             prob=p["prob"], usable=p["usable"], classes=np.asarray(res.classes, dtype=str))
    os.replace(tmp, d / "predictions.npz")
    with np.load(d / "predictions.npz") as z:
        result = score(job, meta, {k: z[k] for k in z.files}, seconds)
    _atomic_json(d / "result.json", {**result.to_dict(), "settings": settings(ctx, job)})
    return result.to_dict()


def prepare_features(ctx: Context, jobs: Sequence[Job], progress: bool = True) -> None:
    """Featurise the dataset once per distinct input (into ``cache_dir``) before jobs fan out."""
    from ..io.dataset import open_dataset
    from ..train.data import extract_features

    ds = open_dataset(ctx.dataset)
    specs = {}
    for j in jobs:
        s = _spec(j)
        specs[s.key()] = s
    for s in specs.values():
        extract_features(ds, s, cache_dir=ctx.cache_dir, progress=progress, memo=False)


def run_jobs(jobs: Sequence[Job], ctx: Context, executor: str = "local", workers: int | None = None,
             ray_address: str | None = None, progress: bool = True,
             on_result: Callable[[JobResult], None] | None = None) -> list[JobResult]:
    """Run ``jobs`` (finished ones are read back, not redone); results in job order."""
    from ..io.dataset import open_dataset

    results: dict[str, JobResult] = {}
    todo = []
    meta = open_dataset(ctx.dataset, in_memory=False).meta
    for j in jobs:
        r = load_result(ctx, j, meta)
        if r is not None:
            results[j.key] = r
        else:
            todo.append(j)
    if todo:
        prepare_features(ctx, todo, progress=progress)
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=f"jobs ({executor})", unit="job")

    def done(d: dict[str, Any]) -> None:
        r = JobResult.from_dict(d)
        results[r.job.key] = r
        if bar is not None:
            bar.update(1)
        if on_result is not None:
            on_result(r)

    if todo:
        if executor == "local":
            run_local(todo, ctx, workers, done)
        elif executor == "ray":
            _run_ray(todo, ctx, ray_address, done)
        else:
            raise ValueError(f"executor {executor!r} is not one of local, ray")
    if bar is not None:
        bar.close()
    return [results[j.key] for j in jobs]


def run_local(jobs: Sequence, ctx, workers: int | None, done: Callable, fn: Callable | None = None,
              needs: Sequence[Sequence[int]] | None = None) -> None:
    """``fn(job, ctx)`` (default :func:`run_job`) for every job, in this process or, with more than
    one worker, in a pool of spawned processes (``fn`` then a top-level function); ``done`` gets each
    return value as it comes. ``needs[i]``: the indices of the earlier jobs that job ``i`` reads
    (a co-trained job, its teacher's); in a pool it starts as soon as those are finished."""
    fn = run_job if fn is None else fn
    needs = [set(k) for k in (needs if needs is not None else [()] * len(jobs))]
    if len(needs) != len(jobs) or any(not 0 <= k < i for i, ks in enumerate(needs) for k in ks):
        raise ValueError("run_local: needs must give, for every job, indices of earlier jobs")
    n = max(1, int(workers or min(len(jobs), os.cpu_count() or 1)))
    if n == 1:  # in order: every job after the ones it needs
        for j in jobs:
            done(fn(j, ctx))
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"), initializer=exit_with_parent,
                             initargs=(os.getpid(),)) as pool:
        running: dict = {}
        finished: set[int] = set()
        waiting = list(range(len(jobs)))

        def submit_ready() -> None:
            for i in [i for i in waiting if needs[i] <= finished]:
                waiting.remove(i)
                running[pool.submit(fn, jobs[i], ctx)] = i

        submit_ready()
        while running:
            ready, _ = wait(running, return_when=FIRST_COMPLETED)
            for f in ready:
                finished.add(running.pop(f))
                done(f.result())
            submit_ready()


#: How often a pool worker checks that the process that started it is still there [s].
PARENT_CHECK_S = 1.0


def exit_with_parent(parent_pid: int, period_s: float = PARENT_CHECK_S) -> None:
    """Pool-worker initializer: a daemon thread ends the worker once ``parent_pid`` is no longer its
    parent (the sweep was killed), so no orphan goes on training into a job folder that a rerun
    may be writing. An unfinished job leaves no ``result.json`` and is redone on resume."""
    import threading

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(period_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def connect_ray(address: str | None, num_cpus: int | None = None):
    """``ray.init`` on ``address`` (an existing cluster) or a local one; a clear error when Ray is
    missing or the address does not answer."""
    try:
        import ray
    except ImportError:
        raise ValueError("--executor ray needs Ray: pip install 'waveman[ray]'") from None
    if ray.is_initialized():
        return ray
    if address and address != "auto":
        _check_reachable(address)
    try:
        if address:
            ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    except (ConnectionError, RuntimeError, TimeoutError, ValueError) as exc:
        raise ValueError(f"--ray-address {address!r}: cannot join the Ray cluster ({exc})") from None
    return ray


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Ray retries an unreachable head for minutes; a plain TCP connect answers in seconds."""
    import socket

    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"--ray-address {address!r}: expected HOST:PORT (or ray://HOST:PORT, or auto)")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ValueError(f"--ray-address {address!r}: the Ray head does not answer ({exc})") from None


def _run_ray(jobs: Sequence[Job], ctx: Context, address: str | None, done: Callable) -> None:
    ray = connect_ray(address)
    remote = ray.remote(num_cpus=1)(run_job)
    pending = [remote.remote(j, ctx) for j in jobs]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        for r in ready:
            done(ray.get(r))


def dataset_digest(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
