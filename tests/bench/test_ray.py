"""The same bench jobs as Ray tasks on a local Ray instance: the same results as the process pool.
Skipped when ray (the optional extra `manidp[ray]`) is not installed."""

import shutil
from pathlib import Path

import pytest

import manidp
from manidp.bench.executor import Job, RayExecutor
from manidp.bench.pipeline import run_bench

from .tiny import tiny_config, without_timing

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow  # a local Ray instance takes 15-70 s to start its workers on 2 cores


def _square(x: int) -> dict:
    import torch

    return {"x": x * x, "threads": torch.get_num_threads()}


@pytest.fixture(scope="module")
def local_ray():
    source = str(Path(manidp.__file__).resolve().parents[1])  # Ray's workers import this copy of manidp
    mp = pytest.MonkeyPatch()
    mp.setenv("PYTHONPATH", source)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()
    mp.undo()


def test_jobs_run_as_ray_tasks_with_their_thread_budget(local_ray):
    ex = RayExecutor(workers=2)
    out = ex.run([Job(f"j{i}", _square, {"x": i}) for i in range(3)])
    assert {k: v["x"] for k, v in out.items()} == {"j0": 0, "j1": 1, "j2": 4}
    assert all(v["threads"] == 1 for v in out.values())  # 3 jobs on 2 CPUs: one thread each


def test_bench_on_ray_matches_the_process_pool(local_ray, finished, tmp_path):
    out, results = finished
    for part in ("demos", "profile", "train"):
        shutil.copytree(out / "box_lifting" / part, tmp_path / "box_lifting" / part)
    again = run_bench(tiny_config(), tmp_path, executor=RayExecutor(workers=2))
    assert without_timing(again) == without_timing(results)
