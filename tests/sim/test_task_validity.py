"""DESIGN's validity test of a benchmark task: posture decides success, and the TCI says so.

The default suite runs a few episodes per task; the slow-marked test runs the full check on 50 seeds."""

import pytest

from manidp.sim.validate import ValidationConfig, validate_task

TASKS = ["box_lifting", "plug_removal", "plate_wiping", "charger_plugging"]


def _check(result: dict, compatible: float, incompatible: float) -> None:
    assert result["compatible"] >= compatible
    assert result["incompatible"] <= incompatible
    assert result["idle"] == 0.0
    assert result["replay_agreement"] >= 0.9
    # the posture's capacity TCI separates the experts clearly (about 1.0 / 0.77, 0.65 / 0.44, 1.0 / 0.79,
    # 0.67 / 0.44)
    assert result["tci"]["compatible"] >= result["tci"]["incompatible"] + 0.1


@pytest.mark.parametrize("task", TASKS)
def test_task_validity_quick(task):
    _check(validate_task(ValidationConfig(task, episodes=3, replays=2), progress=False), 2 / 3, 1 / 3)


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_task_validity_on_50_seeds(task):
    _check(validate_task(ValidationConfig(task, episodes=50, replays=10), progress=False), 0.9, 0.5)
