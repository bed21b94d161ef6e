"""Thread budgets of processes side by side: their sum never exceeds the cores."""

import os

import pytest
import torch

from manidp.errors import InvalidInputError
from manidp.utils.threads import THREAD_ENV, limit_threads, max_processes, thread_budget, thread_env


@pytest.mark.parametrize("cores", [1, 2, 3, 4, 7, 16, 64])
@pytest.mark.parametrize("processes", [1, 2, 3, 5, 8])
def test_budget_fits_the_cores(cores, processes):
    per = thread_budget(processes, cores)
    assert per >= 1
    n = min(processes, cores)  # with more processes than cores each still gets one thread
    if processes <= cores:
        assert per * processes <= cores
        assert (per + 1) * processes > cores  # and no core is left that a thread each could use
    assert max_processes(processes, cores) == n


def test_budget_examples():
    assert thread_budget(1, 2) == 2
    assert thread_budget(2, 2) == 1
    assert thread_budget(3, 16) == 5
    assert thread_budget(4, 2) == 1


@pytest.mark.parametrize("bad", [0, -1, 1.5, "2"])
def test_bad_counts_are_refused(bad):
    with pytest.raises(InvalidInputError, match="positive integer"):
        thread_budget(bad, 2)
    with pytest.raises(InvalidInputError, match="positive integer"):
        thread_budget(1, bad)
    with pytest.raises(InvalidInputError, match="positive integer"):
        thread_env(bad)


def test_limit_threads_sets_torch_numba_and_the_environment(monkeypatch):
    import numba

    before, numba_before = torch.get_num_threads(), numba.get_num_threads()
    pools = [name for name in THREAD_ENV if name != "NUMBA_NUM_THREADS"]  # numba's is fixed per process
    for name in pools:
        monkeypatch.setenv(name, "8")
    try:
        assert limit_threads(1) == 1
        assert torch.get_num_threads() == 1 and numba.get_num_threads() == 1
        assert all(os.environ[name] == "1" for name in pools)
    finally:
        torch.set_num_threads(before)
        numba.set_num_threads(numba_before)
