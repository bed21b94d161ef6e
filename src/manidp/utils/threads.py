"""Thread budgets for processes that run side by side.

Each process's torch intra-op pool, its OpenMP / MKL pools and numba's pool default to one
thread per core; two such processes on a 2-core machine oversubscribe it (measured: `manidp
train` with 2 torch threads beside one other busy process ran 30x slower). `thread_budget`
splits the cores between the processes, `limit_threads` applies one process's share.
"""

from __future__ import annotations

import os

from manidp.errors import InvalidInputError

THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")


def available_cores() -> int:
    """Cores this process may run on (its affinity mask where the system has one), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def thread_budget(processes: int, cores: int | None = None) -> int:
    """Threads per process so that `processes` processes together use at most `cores` threads
    (never fewer than 1 each: with more processes than cores each gets 1, and the caller should
    run fewer processes; see `max_processes`)."""
    if not isinstance(processes, int) or processes < 1:
        raise InvalidInputError(f"processes must be a positive integer, got {processes!r}")
    cores = available_cores() if cores is None else cores
    if not isinstance(cores, int) or cores < 1:
        raise InvalidInputError(f"cores must be a positive integer, got {cores!r}")
    return max(1, cores // processes)


def max_processes(requested: int, cores: int | None = None) -> int:
    """How many single-threaded processes fit: `requested` capped at the cores (at least 1)."""
    if not isinstance(requested, int) or requested < 1:
        raise InvalidInputError(f"workers must be a positive integer, got {requested!r}")
    cores = available_cores() if cores is None else cores
    return max(1, min(requested, cores))


def thread_env(threads: int) -> dict[str, str]:
    """The environment variables that cap a child process's OpenMP / MKL / BLAS / numba pools."""
    if not isinstance(threads, int) or threads < 1:
        raise InvalidInputError(f"threads must be a positive integer, got {threads!r}")
    return {name: str(threads) for name in THREAD_ENV}


def limit_threads(threads: int) -> int:
    """Cap this process at `threads` threads: torch's intra-op pool, the environment variables that
    later-started pools (and child processes) read, and numba's pool if numba is loaded. Returns
    `threads`. Meant as the first call of a worker process.

    NUMBA_NUM_THREADS is left as it is in this process: numba re-reads it and refuses any value
    other than the one its pool was launched with; its active thread count is set instead."""
    os.environ.update({k: v for k, v in thread_env(threads).items() if k != "NUMBA_NUM_THREADS"})
    try:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    except (ImportError, ValueError):  # numba absent, or its pool already fixed smaller
        pass
    import torch

    torch.set_num_threads(threads)  # last: launching numba's OpenMP layer resets OpenMP's count
    return threads
