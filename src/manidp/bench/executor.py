"""Running a batch of independent jobs: in this process, in a local process pool (default), or as
Ray tasks on a cluster (`--ray [ADDRESS]`). All three give the same outputs: a job's result
depends only on its arguments (seeded), never on where or in which order it runs.

Threads: the jobs that run at once share the cores (`manidp.utils.threads.thread_budget`): each
pool process caps its torch, OpenMP / MKL and numba pools at its share before it imports the work,
so that N processes never run more than the machine's cores between them. Ray tasks ask for
their threads as `num_cpus`, so Ray places no more of them on a node than it has cores.

A failing job does not stop the jobs already running (what they finish is kept); the pending
ones are cancelled and the first error is raised once the running ones have ended.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any

from tqdm.auto import tqdm

from manidp.errors import InvalidInputError
from manidp.utils.process import die_with_parent
from manidp.utils.threads import available_cores, limit_threads, thread_budget


@dataclass
class Job:
    """One unit of work: `fn(**kwargs)` (a module-level function: it is pickled), named `key`;
    `max_threads` caps its threads below the budget (an episode at batch 1 gains nothing from a
    second thread, and loses much when the cores are busy); `gpus` for a training job on CUDA."""

    key: str
    fn: Callable[..., Any]
    kwargs: dict[str, Any] = field(default_factory=dict)
    gpus: float = 0.0
    max_threads: int | None = None

    def threads(self, budget: int) -> int:
        return budget if self.max_threads is None else max(1, min(budget, self.max_threads))


def run_job(fn: Callable[..., Any], kwargs: dict[str, Any], threads: int) -> Any:
    """A job in a worker: cap the threads, then run it (offscreen rendering through EGL, as the
    tests and the CLI use, unless the environment names another backend)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    limit_threads(threads)
    return fn(**kwargs)


def _init_worker(threads: int) -> None:
    die_with_parent()  # a killed bench leaves no orphaned workers
    os.environ.setdefault("MUJOCO_GL", "egl")
    limit_threads(threads)


def _progress(total: int, desc: str) -> tqdm:
    return tqdm(total=total, desc=desc, unit="job", file=sys.stderr, disable=total <= 1)


class LocalExecutor:
    """Jobs in up to `workers` spawned processes (default: the cores), or in this process when only
    one runs at a time (workers=1 or a single job). `threads`: per job, instead of the budget."""

    def __init__(self, workers: int | None = None, threads: int | None = None) -> None:
        self.workers = available_cores() if workers is None else workers
        if not isinstance(self.workers, int) or self.workers < 1:
            raise InvalidInputError(f"workers must be a positive integer, got {workers!r}")
        if threads is not None and (not isinstance(threads, int) or threads < 1):
            raise InvalidInputError(f"threads must be a positive integer, got {threads!r}")
        self.fixed_threads = threads

    def describe(self) -> str:
        return f"local process pool, {self.workers} worker(s)"

    def run(self, jobs: list[Job], desc: str = "jobs") -> dict[str, Any]:
        """{job.key: result} of every job."""
        if not jobs:
            return {}
        n = min(self.workers, len(jobs))
        threads = self.fixed_threads or thread_budget(n)
        if n == 1:
            results = {}
            for job in jobs:
                results[job.key] = run_job(job.fn, job.kwargs, job.threads(threads))
            return results
        results: dict[str, Any] = {}
        errors: list[BaseException] = []
        bar = _progress(len(jobs), desc)
        ctx = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(n, mp_context=ctx, initializer=_init_worker, initargs=(threads,))
        try:
            # a pool process keeps the budget; a capped job lowers it for its own run only
            pending = {
                pool.submit(run_job, job.fn, job.kwargs, job.threads(threads)): job.key for job in jobs
            }
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    key = pending.pop(fut)
                    if fut.cancelled():
                        continue
                    err = fut.exception()
                    if err is not None:
                        if not errors:
                            for other in pending:
                                other.cancel()  # those not started yet
                        errors.append(err)
                    else:
                        results[key] = fut.result()
                    bar.update(1)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        finally:
            bar.close()
        pool.shutdown(wait=True)
        if errors:
            raise errors[0]
        return results


class RayExecutor:
    """The same jobs as Ray tasks. `address`: a running cluster ("auto", "ray://host:10001", ...)
    or "" / None for a local instance with `workers` CPUs (default: the cores). The output folder
    must be reachable under the same path from every node (a shared file system)."""

    def __init__(
        self, address: str | None = None, workers: int | None = None, threads: int | None = None
    ) -> None:
        try:
            import ray
        except ImportError as err:
            raise InvalidInputError(
                "--ray needs the ray package: pip install 'manidp[ray]' (or pip install 'ray>=2.9')"
            ) from err
        self.ray = ray
        self.address = address or None
        self.fixed_threads = threads
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": True}
            if self.address is None:
                kwargs["num_cpus"] = available_cores() if workers is None else workers
            ray.init(address=self.address, **kwargs)
        self.cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        self.node_cpus = max(1, min((int(n["Resources"].get("CPU", 1)) for n in nodes), default=self.cpus))

    def describe(self) -> str:
        return f"Ray at {self.address or 'a local instance'}, {self.cpus} CPU(s)"

    def run(self, jobs: list[Job], desc: str = "jobs") -> dict[str, Any]:
        if not jobs:
            return {}
        ray = self.ray
        budget = self.fixed_threads or thread_budget(min(len(jobs), self.cpus), cores=self.node_cpus)
        task = ray.remote(run_job)
        refs = {}
        for job in jobs:
            n = job.threads(budget)
            options = task.options(num_cpus=n, num_gpus=job.gpus, max_retries=0)
            refs[options.remote(job.fn, job.kwargs, n)] = job.key
        results: dict[str, Any] = {}
        errors: list[BaseException] = []
        bar = _progress(len(jobs), desc)
        try:
            pending = list(refs)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    try:
                        results[refs[ref]] = ray.get(ref)
                    except Exception as err:  # a RayTaskError is also an instance of the job's error
                        errors.append(err)
                    bar.update(1)
        except BaseException:
            for ref in refs:
                ray.cancel(ref)
            raise
        finally:
            bar.close()
        if errors:
            raise errors[0]
        return results


def make_executor(
    workers: int | None = None, ray: str | None = None, threads: int | None = None
) -> LocalExecutor | RayExecutor:
    """The process pool, or Ray when `ray` is given ("" for a local Ray instance)."""
    return LocalExecutor(workers, threads) if ray is None else RayExecutor(ray, workers, threads)
