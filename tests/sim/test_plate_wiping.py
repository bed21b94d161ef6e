"""Plate wiping v1: the plate starts free on the table at a random pose, the left hand grasps its
handle by a closing grasp and lifts it; the observation does not show the hidden threshold."""

import numpy as np
import pytest

from manidp import sim
from manidp.sim.validate import HoldStart

TASK = "plate_wiping"
SEED = 60012  # tuning seeds only (60000-69999)


@pytest.fixture(scope="module")
def env():
    e = sim.make(TASK)
    yield e
    e.close()


def test_reset_places_a_free_plate_over_the_range(env):
    xs, ys, yaws = [], [], []
    robot = {i for i in range(env.model.nbody) if env.model.body(i).name.startswith("vx300s_")}
    for k in range(40):
        env.reset(seed=60100 + k)
        assert not env.data.eq_active.any()
        body = env.task.plate_body
        assert env.model.body_parentid[body] == 0 and body not in robot
        x, y, _ = env.data.xpos[body]
        xs.append(x), ys.append(y)
        w, _, _, z = env.data.qpos[env.task.qadr + 3 : env.task.qadr + 7]
        yaws.append(2 * np.arctan2(z, w))
    assert np.ptp(xs) >= 0.10 and np.ptp(ys) >= 0.10
    assert np.max(np.abs(yaws)) <= env.task.info.yaw_range + 1e-3 and np.ptp(yaws) > env.task.info.yaw_range


def test_first_observation_does_not_show_the_threshold(env):
    lo, hi = env.task.info.difficulty
    a, _ = env.reset(seed=SEED, options={"difficulty": lo})
    b, info = env.reset(seed=SEED, options={"difficulty": hi})
    for key in ("qpos", "qvel", "object_state"):
        np.testing.assert_array_equal(a[key], b[key])
    assert info["difficulty"] == hi and env.task.threshold == hi


def test_idle_neither_grasps_nor_cleans(env):
    policy = HoldStart()
    obs, _ = env.reset(seed=SEED)
    for _ in range(40):
        obs, _, _, _, info = env.step(policy(obs))
    assert not env.task.grasp.active(env.data) and not info["success"]
    assert obs["object_state"][7] == 0.0


def test_open_touch_does_not_grasp_closing_does_and_lifts(env):
    """The steady compatible expert: no grasp while the pad touches with an open gripper; the
    grasp engages once it closes, and the plate is lifted off the table."""
    expert = sim.make_expert(TASK, 0.1, SEED, style="steady")
    obs, _ = env.reset(seed=SEED)
    grasped_open, lifted = False, False
    for _ in range(70):
        obs, *_ = env.step(expert(obs))
        if env.task.grasp.active(env.data) and obs["qpos"][6] > 0.5:
            grasped_open = True
        if env.task.grasp.active(env.data) and env.data.xpos[env.task.plate_body][2] > 0.25:
            lifted = True
    assert not grasped_open and lifted


def _episode(env, posture: float, difficulty: float) -> dict:
    expert = sim.make_expert(TASK, posture, SEED, style="steady")
    obs, info = env.reset(seed=SEED, options={"difficulty": difficulty})
    for _ in range(env.task.info.episode_steps):
        obs, _, _, _, info = env.step(expert(obs))
        if expert.done:
            break
    return info


def test_posture_is_a_margin_at_the_hard_end(env):
    """At the hardest threshold the compatible expert cleans the strip and the incompatible one
    (same plan, a steep gripper pitch) cannot press hard enough."""
    hi = env.task.info.difficulty[1]
    assert _episode(env, 0.2, hi)["success"]
    assert not _episode(env, 0.9, hi)["success"]


def test_incompatible_succeeds_with_ten_times_the_torque():
    env = sim.make(TASK, torque_scale=10.0)
    try:
        assert _episode(env, 0.9, env.task.info.difficulty[1])["success"]
    finally:
        env.close()


def test_object_state_holds_the_plate_pose(env):
    obs, _ = env.reset(seed=SEED)
    state = obs["object_state"]
    np.testing.assert_allclose(state[:3], env.data.site_xpos[env.task.face])
    np.testing.assert_allclose(np.linalg.norm(state[3:7]), 1.0, atol=1e-9)
