"""Charger plugging: the charger hangs level, the fit engages only on an aligned slow entry, the grip
locks only when the gripper closes, and the steep posture fails through the torque limits alone."""

import numpy as np
import pytest

from manidp import sim
from manidp.sim.rollout import run_episode
from manidp.sim.tasks.charger_plugging import DEPTH, ENGAGE_LATERAL
from manidp.sim.validate import VALIDATION_SEED

TASK = "charger_plugging"


@pytest.fixture(scope="module")
def env():
    e = sim.make(TASK)
    yield e
    e.close()


def _prong_slope(env) -> float:
    """z component of the prong's direction (world): 0 when it is level."""
    return float(env.data.xmat[env.task.charger].reshape(3, 3)[2, 0])


def _run(env, policy, seed: int, watch=None):
    obs, info = env.reset(seed=seed)
    for _ in range(env.task.info.episode_steps):
        obs, _, _, _, info = env.step(policy(obs))
        if watch is not None:
            watch(env)
    return obs, info


class RandomWalk:
    """Normal steps of 0.05 rad (and gripper opening) per control step from the start posture."""

    def __init__(self, env, seed: int) -> None:
        self.low, self.high = env.action_space.low, env.action_space.high
        self.rng, self.q = np.random.default_rng(seed), None

    def __call__(self, obs):
        if self.q is None:
            self.q = obs["qpos"].copy()
        self.q = np.clip(self.q + self.rng.normal(0.0, 0.05, 14), self.low, self.high)
        return self.q.copy()


def test_environment_and_start_state(env):
    obs, info = env.reset(seed=5)
    assert env.observation_space.contains(obs) and obs["object_state"].shape == (8,)
    np.testing.assert_allclose(obs["bme"], env.arm.brm(obs["qpos"]).numpy())
    lo, hi = env.task.info.difficulty
    assert lo <= info["difficulty"] <= hi and not info["success"]
    assert env.model.dof_frictionloss[env.task.fit_dof] == info["difficulty"]
    state = obs["object_state"]
    assert abs(state[6]) < 1e-5 and state[7] == 0.0  # not inserted, not engaged
    assert np.linalg.norm(state[:3] - state[3:6]) > 0.1  # the prong starts far from the mouth
    assert abs(_prong_slope(env)) < 0.02  # the charger hangs level from the start


def test_charger_hangs_level_whatever_the_hand_pitch(env):
    """With the gripper open the charger pivots on its pin: the steep hand pitches by about 1.4 rad,
    the prong stays level."""
    expert = sim.make_expert(TASK, posture=1.0, seed=0)
    obs, _ = env.reset(seed=VALIDATION_SEED)
    for _ in range(32):  # approach: the prong 4 cm in front of the mouth, settled
        obs, *_ = env.step(expert(obs))
    hand_x = env.data.xmat[env.task.grip].reshape(3, 3)[:, 0]
    assert np.arcsin(-hand_x[2]) > 1.2  # the right gripper points steeply down
    assert abs(_prong_slope(env)) < 0.03


def test_fit_does_not_engage_on_a_touch_off_the_mouth(env):
    """The same plan aimed 12 mm above the bore's axis: the prong's tip meets the socket's face
    beside the bore, pressed by the servos; the fit never engages and nothing goes in."""
    seed = VALIDATION_SEED
    obs, _ = env.reset(seed=seed)
    aimed = {**obs, "object_state": obs["object_state"] + np.array([0, 0, 0, 0, 0, 0.012, 0, 0])}
    expert = sim.make_expert(TASK, posture=0.0, seed=seed)
    expert(aimed)  # plan from the shifted mouth; later calls follow that plan
    closest = []
    obs, info = _run(
        env, lambda o: expert(o), seed, lambda e: closest.append(e.task._tip_in_mouth(e.data)[0])
    )
    local = np.array(closest)
    at_face = np.abs(local[:, 0]) < 0.003
    assert at_face.sum() > 10  # the tip reached the mouth's plane and stayed there ...
    assert np.abs(local[at_face, 1:]).max(axis=1).min() > ENGAGE_LATERAL  # ... off the bore's axis
    assert obs["object_state"][7] == 0.0 and obs["object_state"][6] < 1e-3 and not info["success"]


def test_grip_locks_only_when_the_gripper_closes(env):
    """The compatible expert enters the mouth (the fit engages) and closes its gripper (the pin
    locks); the same plan with the gripper held open never locks the pin."""
    seed = VALIDATION_SEED + 1
    for opening, locks in ((None, True), (1.0, False)):
        expert = sim.make_expert(TASK, posture=0.0, seed=seed)
        locked = []

        def policy(obs, expert=expert, opening=opening):
            action = expert(obs)
            if opening is not None:
                action[13] = opening
            return action

        obs, _ = _run(
            env, policy, seed, lambda e, locked=locked: locked.append(e.data.eq_active[e.task.lock])
        )
        assert obs["object_state"][7] == 1.0  # the fit engaged either way
        assert any(locked) == locks


def test_random_walk_and_rescue(env):
    """A random walk of the setpoints neither engages the fit nor inserts anything; the steep expert
    fails, and succeeds with the arm torque limits raised tenfold (its failure is the torque
    limits' doing)."""
    for seed in (VALIDATION_SEED, VALIDATION_SEED + 1):
        obs, info = _run(env, RandomWalk(env, seed), seed)
        assert obs["object_state"][7] == 0.0 and not info["success"]
    strong = sim.make(TASK, torque_scale=10.0)
    for seed in (VALIDATION_SEED + 2, VALIDATION_SEED + 3):
        weak = run_episode(env, sim.make_expert(TASK, posture=1.0, seed=seed), seed)
        rescued = run_episode(strong, sim.make_expert(TASK, posture=1.0, seed=seed), seed)
        assert weak.object_state[-1, 7] == 1.0 and weak.object_state[-1, 6] < DEPTH / 5  # entered, stuck
        assert rescued.success and rescued.object_state[-1, 6] > DEPTH
    strong.close()


@pytest.mark.slow
def test_random_walk_and_rescue_on_50_seeds(env):
    seeds = [VALIDATION_SEED + i for i in range(50)]
    walks = [run_episode(env, RandomWalk(env, [s, 99]), s).success for s in seeds]
    strong = sim.make(TASK, torque_scale=10.0)
    rescued = [run_episode(strong, sim.make_expert(TASK, "incompatible", seed=s), s).success for s in seeds]
    strong.close()
    assert np.mean(walks) == 0.0 and np.mean(rescued) >= 0.8
