"""DESIGN's validity test of a benchmark task, on seeds no one tuned the tasks on: the task needs
feedback, posture decides success through a margin, and the mechanism is the limit the task blames.

The default suite runs one seed per policy and the two corners of the grid at the hard end of the
demand (the compatible posture succeeds there, the incompatible one fails); the slow-marked test
runs the full validation with the mechanism checks on 50 seeds, as `manidp validate-task
--mechanism` does for the README's table."""

import json
from pathlib import Path

import pytest

from manidp import sim
from manidp.sim.validate import ValidationConfig, validate_task

TASKS = sorted(sim.TASKS)


@pytest.mark.parametrize("task", TASKS)
def test_task_validity_quick(task):
    cfg = ValidationConfig(
        task,
        episodes=1,
        replays=1,
        other_seeds=1,
        mean_episodes=1,
        mixed=1,
        grid_seeds=1,
        grid_postures=(0.0, 1.0),
        grid_levels=(1.0,),
    )
    result = validate_task(cfg, progress=False)
    assert result["compatible"] == 1.0
    assert result["idle"] == 0.0 and result["random_walk"] == 0.0
    assert result["determinism"]["agreement"] == 1.0 and result["determinism"]["recorded_success"] == 1.0
    # at the hardest demand only the compatible posture succeeds
    assert result["grid"]["success"] == [[1.0], [0.0]]
    assert result["tci"]["compatible"] > result["tci"]["incompatible"]


PUBLISHED = Path(__file__).parents[2] / "docs" / "results" / "tasks_v1"


def _published(task: str) -> dict:
    return json.loads((PUBLISHED / f"{task}.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_task_validity_and_mechanism_on_50_seeds(task):
    """On the published report's own seeds (plate wiping was revalidated on fresh ones after its
    placement was widened: `seed_offset`), which it must reproduce exactly."""
    published = _published(task)
    offset = published.get("seed_offset", 0)
    cfg = ValidationConfig(task, episodes=50, replays=10, mechanism=True, workers=2, seed_offset=offset)
    result = validate_task(cfg, progress=False)
    for key in ("compatible", "incompatible", "idle", "random_walk", "grid", "replay_mean"):
        assert result[key] == published[key], key
    failed = {k: c for k, c in result["criteria"].items() if not c["holds"]}
    assert not failed, failed
    grid = result["grid"]["success"]
    assert grid[0][-1] >= 0.6 and grid[-1][-1] <= 0.4  # posture decides at the hard end
    assert sum(grid[-1]) > grid[-1][-1]  # and the incompatible posture works at an easier demand
    # the incompatible expert runs some joint close to the deciding limit (box lifting's wrists at
    # 0.87-0.89 of it on average over the episodes' peaks, the other tasks' at 0.99 or more)
    limit = result["demand"]["limit"]
    assert max(result["demand"]["incompatible"][f"peak_{limit}_fraction_of_limit"]) >= 0.85
