import warnings

import gymnasium as gym
import numpy as np
import pytest

from manidp import sim
from manidp.errors import InvalidInputError, ShapeError


@pytest.fixture(scope="module")
def env():
    e = sim.make("box_lifting")
    yield e
    e.close()


def _rollout(env, policy, seed: int):
    obs, info = env.reset(seed=seed)
    states = [obs["object_state"].copy()]
    for _ in range(env.task.info.episode_steps):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        states.append(obs["object_state"].copy())
    assert truncated and not terminated
    return np.array(states), obs, info


def test_spaces_match_the_documentation(env):
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["qpos"].shape == (14,) and obs["qvel"].shape == (14,) and obs["bme"].shape == (3, 3)
    assert obs["object_state"].shape == (7,)
    assert env.action_space.shape == (14,)
    assert env.action_space.low[6] == 0.0 and env.action_space.high[13] == 1.0
    assert set(info) == {"success", "tci", "difficulty", "phase"}
    lo, hi = env.task.info.difficulty
    assert lo <= info["difficulty"] <= hi and 0 < info["tci"] <= 1 and info["phase"] == 0.0
    np.testing.assert_allclose(obs["bme"], env.arm.bam(obs["qpos"]).numpy())


def test_registered_with_gymnasium():
    e = gym.make("manidp/BoxLifting-v1")
    obs, _ = e.reset(seed=1)
    assert obs["qpos"].shape == (14,)
    e.close()


def test_bad_actions_raise_and_targets_are_clipped(env):
    env.reset(seed=0)
    with pytest.raises(ShapeError, match="14 values"):
        env.step(np.zeros(12))
    bad = env.arm.home.numpy().copy()
    bad[3] = np.nan
    with pytest.raises(InvalidInputError, match=r"NaN or inf at indices \[3\]"):
        env.step(bad)
    far = env.arm.home.numpy().copy()
    far[1], far[6] = 10.0, 5.0
    np.testing.assert_allclose(env.check_action(far)[[1, 6]], [env.action_space.high[1], 1.0])


def test_same_seed_same_trajectory(env):
    home = env.arm.home.numpy()
    expert_a = sim.make_expert("box_lifting", posture=0.0, seed=3)
    a, _, _ = _rollout(env, expert_a, seed=3)
    expert_b = sim.make_expert("box_lifting", posture=0.0, seed=3)
    b, _, _ = _rollout(env, expert_b, seed=3)
    np.testing.assert_array_equal(a, b)
    c, _, _ = _rollout(env, lambda obs: home, seed=4)
    assert not np.allclose(a[0], c[0])  # another seed places the box elsewhere


def test_box_lifting_success_depends_on_posture(env):
    _, _, good = _rollout(env, sim.make_expert("box_lifting", posture=0.0, seed=0), seed=0)
    _, _, steep = _rollout(env, sim.make_expert("box_lifting", posture=1.0, seed=0), seed=0)
    assert good["success"] and not steep["success"]


def test_idle_fails_and_an_expert_succeeds(env, touch_ball_task):
    home = env.arm.home.numpy()
    _, _, idle = _rollout(env, lambda obs: home, seed=0)
    assert not idle["success"]  # box_lifting: holding the start posture never lifts the box
    touch = sim.make(touch_ball_task)
    _, _, idle = _rollout(touch, lambda obs: touch.arm.home.numpy(), seed=0)
    _, _, good = _rollout(touch, sim.make_expert(touch_ball_task, posture=0.0, seed=0), seed=0)
    touch.close()
    assert not idle["success"] and good["success"]  # the success test goes both ways


def test_speed_limit_is_enforced(env):
    env.reset(seed=0)
    target = env.arm.home.numpy().copy()
    target[0] += 2.0  # waist: 2 rad away, the limit is pi rad/s
    obs, *_ = env.step(target)
    moved = obs["qpos"][0] - env.arm.home.numpy()[0]
    assert 0.05 < moved <= np.pi * 0.1 + 1e-3


def test_unknown_task_and_camera():
    with pytest.raises(InvalidInputError, match="unknown task"):
        sim.make("juggling")
    with pytest.raises(InvalidInputError, match="unknown camera"):
        sim.make("box_lifting", cameras=("ceiling",))
    with pytest.raises(InvalidInputError, match="posture must"):
        sim.make_expert("box_lifting", posture=1.5)


def test_plug_removal_environment():
    env = sim.make("plug_removal")
    obs, info = env.reset(seed=2)
    assert env.observation_space.contains(obs) and obs["object_state"].shape == (7,)
    np.testing.assert_allclose(obs["bme"], env.arm.brm(obs["qpos"]).numpy())
    lo, hi = env.task.info.difficulty
    assert lo <= info["difficulty"] <= hi and not info["success"]
    env.close()


def test_plate_wiping_cleans_only_under_force_and_motion():
    env = sim.make("plate_wiping")
    obs, info = env.reset(seed=3)
    assert obs["object_state"][-1] == 0.0 and not info["success"]  # the cleaned fraction
    home_hold = obs["qpos"].copy()
    for _ in range(20):  # holding still: nothing is cleaned
        obs, _, _, _, info = env.step(home_hold)
    assert obs["object_state"][-1] == 0.0
    env.close()


def test_plate_wiping_needs_sustained_wiping_not_a_strike():
    """A random walk of the setpoints strikes and brushes the plate at most: no cell is wiped over
    WIPE_DISTANCE, while the expert's strokes wipe the cells several times over it."""
    from manidp.sim.rollout import run_episode
    from manidp.sim.tasks.plate_wiping import WIPE_DISTANCE
    from manidp.sim.validate import RandomWalk

    env = sim.make("plate_wiping")
    seed = 25_010
    try:
        walk = run_episode(env, RandomWalk(env.action_space.low, env.action_space.high, seed), seed)
        struck = env.task.wiped.copy()
        expert = run_episode(env, sim.make_expert("plate_wiping", "compatible", seed), seed)
        wiped = env.task.wiped.copy()
    finally:
        env.close()
    assert not walk.success and walk.object_state[-1, -1] == 0.0
    assert struck.max() < WIPE_DISTANCE
    assert expert.success and np.median(wiped) >= 4 * WIPE_DISTANCE


def test_every_task_is_registered_with_its_gym_id():
    assert sim.gym_id("plate_wiping") == "manidp/PlateWiping-v1"
    assert set(sim.GYM_IDS) == set(sim.TASKS)
    for task, gym_id in sim.GYM_IDS.items():
        assert gym.spec(gym_id).kwargs == {"task": task}


def test_render_mode_follows_gymnasium():
    e = gym.make("manidp/PlateWiping-v1", render_mode="rgb_array")
    assert e.render_mode == "rgb_array"
    e.reset(seed=0)
    frame = e.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8 and frame.std() > 0
    e.close()
    with pytest.raises(InvalidInputError, match="render_mode"):
        sim.make("plate_wiping", render_mode="human")


@pytest.mark.parametrize("task", sorted(sim.TASKS))
def test_gymnasium_env_checker_passes(task):
    from gymnasium.utils.env_checker import check_env

    e = gym.make(sim.gym_id(task), render_mode="rgb_array")
    try:
        with warnings.catch_warnings():
            # the checker's advice on unbounded observations and unnormalised actions: by design
            warnings.filterwarnings("ignore", message=".*(infinity|symmetric and normalized).*")
            check_env(e.unwrapped)
    finally:
        e.close()


def test_limits_scale_and_peaks_stay_within_them():
    plain, strong = sim.make("plug_removal"), sim.make("plug_removal", torque_scale=10.0, speed_scale=2.0)
    np.testing.assert_allclose(strong.torque_limits, 10 * plain.torque_limits)
    np.testing.assert_allclose(strong.speed_limits, 2 * plain.speed_limits)
    assert plain.torque_limits[1] == 144.0 and plain.torque_limits[4] == 35.0
    plain.record_peaks = True
    obs, _ = plain.reset(seed=0)
    expert = sim.make_expert("plug_removal", posture=1.0, seed=0)
    for _ in range(plain.task.info.episode_steps):
        obs, *_ = plain.step(expert(obs))
    peaks = plain.peaks()
    assert (peaks["torque"] <= plain.torque_limits + 1e-9).all()
    # the steep pull drives some right-arm joint onto its torque limit
    assert (peaks["torque"][6:] >= plain.torque_limits[6:] * (1 - 1e-9)).any()
    assert (peaks["speed"] > 0).all()
    plain.reset(seed=0)
    assert not plain.peaks()["torque"].any()
    plain.close()
    strong.close()


def test_task_info_names_its_deciding_limit():
    from dataclasses import replace

    assert all(t.info.limit in ("torque", "speed") for t in sim.TASKS.values())
    with pytest.raises(InvalidInputError, match="limit must be one of"):
        replace(sim.TASKS["box_lifting"].info, limit="force")
