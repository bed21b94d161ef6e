"""A finished tiny bench run, shared by the bench tests (about 40 s on 2 cores)."""

import pytest
import torch

from manidp.bench.pipeline import run_bench

from .tiny import tiny_config


@pytest.fixture(scope="session")
def finished(tmp_path_factory):
    threads = torch.get_num_threads()
    out = tmp_path_factory.mktemp("bench") / "run"
    results = run_bench(tiny_config(), out)
    torch.set_num_threads(threads)
    return out, results
