"""Demonstration length: the whole episode (default) or until the expert's last phase ends."""

import numpy as np
import pytest

from manidp.errors import InvalidInputError
from manidp.sim.demos import record_demo
from manidp.sim.env import BimanualEnv
from manidp.sim.tasks import TASKS

TASK, SEED = "box_lifting", 2  # seed 2's mixed-posture expert lifts its box


@pytest.fixture(scope="module")
def recordings():
    env = BimanualEnv(TASK)
    try:
        return {length: record_demo(TASK, SEED, env=env, length=length) for length in ("done", "episode")}
    finally:
        env.close()


def test_a_whole_episode_recording_extends_the_done_one_by_its_last_phase(recordings):
    done, whole = recordings["done"], recordings["episode"]
    steps = TASKS[TASK].info.episode_steps
    assert len(done.action) < steps and len(whole.action) == steps
    # the same expert from the same seed: identical up to where the short recording stops
    np.testing.assert_array_equal(whole.action[: len(done.action)], done.action)
    np.testing.assert_array_equal(whole.qpos[: len(done.qpos)], done.qpos)
    # then it keeps to its last phase (holding the box up, re-planned with its setpoint noise)
    tail = whole.action[len(done.action) :]
    assert np.abs(tail - done.action[-1]).max() < 0.1
    assert whole.object_state[-1, 2] - whole.object_state[0, 2] > 0.06  # still up at the end


def test_success_is_judged_where_the_recording_ends(recordings):
    whole = recordings["episode"]
    env = BimanualEnv(TASK)
    try:
        env.reset(seed=SEED)
        for action in whole.action:
            _, _, _, _, info = env.step(action)
    finally:
        env.close()
    assert whole.success == info["success"]


def test_an_unknown_length_is_refused():
    with pytest.raises(InvalidInputError, match="length must be one of"):
        record_demo(TASK, SEED, length="forever")
