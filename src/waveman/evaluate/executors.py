"""Executors of the evaluation jobs: ``local`` (this process, or a pool of spawned processes) and
``ray`` (the same function as Ray tasks; optional ``waveman[ray]``).

Each job runs with one torch thread and its own seeds, so its result does not depend on the
executor or on which jobs run beside it.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import socket
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Callable, Sequence


from ..io.dataset import open_dataset
from ..progress import bar as progress_bar
from .jobstore import Context, load_result, prepare_features, run_job
from .protocol import Job, JobResult


def run_jobs(jobs: Sequence[Job], ctx: Context, executor: str = "local", workers: int | None = None,
             ray_address: str | None = None, progress: bool = True,
             on_result: Callable[[JobResult], None] | None = None) -> list[JobResult]:
    """Run ``jobs`` (finished ones are read back, not redone); results in job order."""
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
        bar = progress_bar(None, True, total=len(todo), desc=f"jobs ({executor})", unit="job")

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
