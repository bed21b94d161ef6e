"""Plug removal v1: the strip lies free at a random pose and is grasped in the episode, the hidden
holding force never shows in the first observation, and posture decides at the hard end of it
through the torque limits (tuning seeds 60000+ only)."""

import numpy as np
import pytest

from manidp import sim
from manidp.sim.rollout import run_episode
from manidp.sim.tasks.plug_removal import HOLD_RANGE, POSTURE_KNOTS, STRIP_YAW, right_pitch

TASK = "plug_removal"


@pytest.fixture(scope="module")
def env():
    e = sim.make(TASK)
    yield e
    e.close()


def test_the_strip_is_placed_free_over_10_x_20_cm_with_yaw(env):
    m, d, task = env.model, env.data, env.task
    xy, yaws = [], []
    for seed in range(60000, 60040):
        env.reset(seed=seed)
        assert not d.eq_active.any()  # nothing welded at reset
        q = d.qpos[task.strip_qadr : task.strip_qadr + 7]
        xy.append(q[:2].copy())
        yaws.append(2 * np.arctan2(q[6], q[3]))
        assert abs(d.qpos[task.qadr]) < 1e-3
    xy = np.array(xy)
    span = xy.max(0) - xy.min(0)
    assert span[0] >= 0.085 and span[1] >= 0.17
    assert max(yaws) > 0.7 * STRIP_YAW and min(yaws) < -0.7 * STRIP_YAW
    body = m.body("strip").id
    assert m.body_parentid[body] == 0 and m.body_parentid[m.body("plug").id] == body


def test_the_holding_force_does_not_show_in_the_first_observation(env):
    lo, hi = env.task.info.difficulty
    a, _ = env.reset(seed=60001, options={"difficulty": lo})
    b, info = env.reset(seed=60001, options={"difficulty": hi})
    for key in ("qpos", "qvel", "object_state"):
        np.testing.assert_array_equal(a[key], b[key])
    assert info["difficulty"] == hi and env.model.dof_frictionloss[env.task.dof] == hi


def test_the_posture_map_is_continuous_and_monotone():
    s = np.linspace(0.0, 1.0, 201)
    pitch = np.array([right_pitch(v) for v in s])
    assert np.all(np.diff(pitch) > 0) and np.abs(np.diff(pitch)).max() < 0.03
    assert POSTURE_KNOTS[0] == 0.0 and POSTURE_KNOTS[-1] == 1.0


def test_at_the_hard_end_only_the_compatible_posture_pulls_unless_torque_is_raised(env):
    seed, hard = 60000, {"difficulty": HOLD_RANGE[1]}
    good = run_episode(env, sim.make_expert(TASK, 0.1, seed, "steady"), seed, until_done=True, options=hard)
    steep = run_episode(env, sim.make_expert(TASK, 0.9, seed, "steady"), seed, until_done=True, options=hard)
    strong = sim.make(TASK, torque_scale=10.0)
    try:
        rescued = run_episode(
            strong, sim.make_expert(TASK, 0.9, seed, "steady"), seed, until_done=True, options=hard
        )
    finally:
        strong.close()
    assert good.success and not steep.success and rescued.success


def test_a_steep_reach_close_to_the_right_base_is_solved():
    """The right arm's reach point of seed 60102 (incompatible posture): the continuation seed pitched
    at 0.3 rad ends against the wrist-angle limit 0.4 off; `place_pad` re-solves from a seed at the
    target's own pitch (this failure made the torque x10 rescue miss the plug)."""
    import torch

    from manidp.sim.tasks.plug_removal import PAD_RADIUS, _hand_rotation, place_pad, solve_ik

    arm = sim.make_expert(TASK, 0.9, 60102, "steady").arm
    pad, heading, pitch = np.array([0.325, 0.525, 0.284]), 3.053, 0.918
    memo: dict = {}
    q = place_pad(arm, 1, pad, heading, pitch, memo, "right_reach")
    rot = _hand_rotation(heading, pitch)
    site = torch.as_tensor(pad) - PAD_RADIUS * rot[:, 0]
    _, err = solve_ik(arm, 1, site, rot, torch.as_tensor(q), iterations=1)
    assert float(err) < 1e-3
