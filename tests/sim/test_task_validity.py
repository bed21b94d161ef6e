"""DESIGN's validity test of a benchmark task: posture decides success, and the TCI says so; and
its mechanism: the incompatible expert succeeds once the task's deciding limit is raised tenfold.

The default suite runs one seed per policy and task (and the plug-removal mechanism on 3 seeds); the
slow-marked tests run the full check, with the mechanism checks, on 50 seeds."""

import pytest

from manidp import sim
from manidp.sim.rollout import run_episode
from manidp.sim.validate import VALIDATION_SEED, RandomWalk, ValidationConfig, validate_task

TASKS = sorted(sim.TASKS)


def _check(result: dict, compatible: float, incompatible: float) -> None:
    assert result["compatible"] >= compatible
    assert result["incompatible"] <= incompatible
    assert result["idle"] == 0.0
    assert result["random_walk"] == 0.0
    assert result["replay_agreement"] >= 0.9
    # the posture's capacity TCI separates the experts clearly (about 1.0 / 0.77, 0.65 / 0.44, 1.0 / 0.79)
    assert result["tci"]["compatible"] >= result["tci"]["incompatible"] + 0.1


@pytest.mark.parametrize("task", TASKS)
def test_task_validity_quick(task):
    """One seed per policy and one replay (the default suite's budget): the compatible expert
    succeeds, the incompatible one, doing nothing and the random walk fail."""
    _check(validate_task(ValidationConfig(task, episodes=1, replays=1), progress=False), 1.0, 0.0)


def test_plug_removal_mechanism_on_3_seeds():
    """Compatible succeeds, a random walk fails, the steep expert fails with the torque limits and
    succeeds with them raised tenfold (the grasp weld no longer engages on a mere touch): on each
    of 3 seeds (the default suite's budget; the slow test checks 50)."""
    seeds = [VALIDATION_SEED + i for i in range(3)]
    plain, strong = sim.make("plug_removal"), sim.make("plug_removal", torque_scale=10.0)
    try:
        good = [
            run_episode(plain, sim.make_expert("plug_removal", "compatible", s), s).success for s in seeds
        ]
        steep = [
            run_episode(plain, sim.make_expert("plug_removal", "incompatible", s), s).success for s in seeds
        ]
        rescued = [
            run_episode(strong, sim.make_expert("plug_removal", "incompatible", s), s).success for s in seeds
        ]
        low, high = plain.action_space.low, plain.action_space.high
        walk = [run_episode(plain, RandomWalk(low, high, s), s).success for s in seeds]
    finally:
        plain.close()
        strong.close()
    assert all(good) and not any(steep)
    assert all(rescued) and not any(walk)


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_task_validity_and_mechanism_on_50_seeds(task):
    cfg = ValidationConfig(task, episodes=50, replays=10, mechanism=True, sweep_seeds=10, workers=2)
    result = validate_task(cfg, progress=False)
    _check(result, 0.9, 0.5)
    assert result["replay"] >= 0.9 * result["replay_recorded"]
    assert result["capacity_rescue"]["success"] >= 0.8
    sweep = result["posture_sweep"]
    assert sweep["success"][0] >= 0.9 and sweep["success"][-1] <= 0.5
    # the deciding limit is reached by the incompatible expert in some joint
    limit = result["demand"]["limit"]
    assert result["demand"]["incompatible"][f"{limit}_saturated_joints"]
