"""The weld grasp engages only when the gripper closes on the object it touches, slowly; never on
a mere touch, a closed gripper bumping into the object, or a moving contact (plug removal's strip
and plug, each grasped in the episode by its own hand)."""

import mujoco
import numpy as np
import pytest

from manidp import sim

SEED = 60000  # a tuning seed


@pytest.fixture(scope="module")
def env():
    e = sim.make("plug_removal")
    yield e
    e.close()


def _until_phase(env, expert, obs, name, limit=200):
    """Step the expert until phase `name` begins (its first command not yet sent)."""
    for _ in range(limit):
        action = expert(obs)
        if expert.phase_log[-1][0] == name:
            return obs, action
        obs, _, _, _, _ = env.step(action)
    raise AssertionError(f"phase {name!r} never began")


def test_touch_with_an_open_gripper_does_not_grasp_closing_does_and_opening_releases(env):
    task = env.task
    obs, _ = env.reset(seed=SEED)
    assert not task.left_grasp.active(env.data) and not task.grasp.active(env.data)
    expert = sim.make_expert("plug_removal", posture=0.0, seed=SEED, style="steady")
    obs, _ = _until_phase(env, expert, obs, "lift")
    assert task.left_grasp.active(env.data)  # the left hand closed on the strip's end face
    obs, _ = _until_phase(env, expert, obs, "close_right")  # the right pad on the plug, open
    right = task.grasp
    assert right.touching(env.data) and right.opening(env.data) > 0.9 and not right.active(env.data)
    obs, _ = _until_phase(env, expert, obs, "pull")
    assert right.active(env.data) and right.opening(env.data) < 0.25
    release = obs["qpos"].copy()
    release[13] = 1.0
    for _ in range(5):
        obs, *_ = env.step(release)
    assert not right.active(env.data) and task.left_grasp.active(env.data)


@pytest.mark.parametrize("side", ["left", "right"])
def test_a_closed_gripper_that_bumps_into_its_object_never_grasps(env, side):
    task = env.task
    grasp = task.left_grasp if side == "left" else task.grasp
    index = 6 if side == "left" else 13
    obs, _ = env.reset(seed=SEED)
    expert = sim.make_expert("plug_removal", posture=0.0, seed=SEED, style="steady")
    touched = False
    for _ in range(task.info.episode_steps):
        action = expert(obs)
        action[index] = 0.0  # this gripper closed all episode
        obs, _, _, _, info = env.step(action)
        touched |= grasp.touching(env.data)
        assert not grasp.active(env.data)
    assert touched and not info["success"]


def test_no_grasp_while_the_pad_moves_relative_to_the_plug(env):
    grasp = env.task.grasp
    obs, _ = env.reset(seed=SEED)
    expert = sim.make_expert("plug_removal", posture=0.0, seed=SEED, style="steady")
    obs, _ = _until_phase(env, expert, obs, "close_right")
    assert grasp.touching(env.data) and not grasp.active(env.data)
    m, d = env.model, env.data
    fingers = [m.jnt_qposadr[m.joint(f"vx300s_right/{f}_finger").id] for f in ("left", "right")]
    d.qpos[fingers] = [0.021, -0.021]  # the gripper closed, at this very moment
    d.qvel[env.task.dof] = 0.2  # the plug slides at 0.2 m/s under the pad
    mujoco.mj_forward(m, d)
    grasp.update(m, d)
    assert not grasp.active(d) and grasp.relative_speed(m, d) > 0.1
    d.qvel[env.task.dof] = 0.0
    mujoco.mj_forward(m, d)
    grasp.update(m, d)
    assert grasp.active(d)  # the same closed touch at rest grasps
    np.testing.assert_allclose(m.eq_data[grasp.weld, 10], 1.0)
