"""The weld grasp engages only when the gripper closes on the object it touches, slowly; never on
a mere touch, a closed gripper bumping into the object, or a moving contact (plug removal's plug)."""

import mujoco
import numpy as np
import pytest

from manidp import sim
from manidp.sim.tasks.plug_removal import CLOSE_STEP


@pytest.fixture(scope="module")
def env():
    e = sim.make("plug_removal")
    yield e
    e.close()


def _run(env, policy, steps, obs):
    for _ in range(steps):
        obs, _, _, _, info = env.step(policy(obs))
    return obs, info


def test_touch_with_an_open_gripper_does_not_grasp_closing_does_and_opening_releases(env):
    grasp = env.task.grasp
    obs, _ = env.reset(seed=0)
    expert = sim.make_expert("plug_removal", posture=0.0, seed=0)
    obs, _ = _run(env, expert, 30, obs)  # the planned touch, gripper still open
    assert grasp.touching(env.data) and grasp.opening(env.data) > 0.9 and not grasp.active(env.data)
    obs, _ = _run(env, expert, CLOSE_STEP + 1 - 30, obs)
    assert grasp.active(env.data) and grasp.opening(env.data) < 0.25
    release = obs["qpos"].copy()
    release[13] = 1.0
    obs, _ = _run(env, lambda o: release, 5, obs)
    assert not grasp.active(env.data)


def test_a_closed_gripper_that_bumps_into_the_plug_never_grasps(env):
    obs, _ = env.reset(seed=0)
    expert = sim.make_expert("plug_removal", posture=0.0, seed=0)

    def closed(o):
        a = expert(o)
        a[13] = 0.0
        return a

    touched = False
    for _ in range(env.task.info.episode_steps):
        obs, _, _, _, info = env.step(closed(obs))
        touched |= env.task.grasp.touching(env.data)
        assert not env.task.grasp.active(env.data)
    assert touched and not info["success"]


def test_no_grasp_while_the_pad_moves_relative_to_the_plug(env):
    grasp = env.task.grasp
    obs, _ = env.reset(seed=0)
    obs, _ = _run(env, sim.make_expert("plug_removal", posture=0.0, seed=0), 30, obs)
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
