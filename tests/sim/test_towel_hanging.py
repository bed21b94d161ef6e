"""Towel hanging v1: the towel starts free on its rest (nothing attached), placed at random; both
hands grasp the top panel's ends by closing grasps and the steep (compatible) expert hangs it."""

import numpy as np
import pytest

from manidp import sim
from manidp.sim.rollout import run_episode
from manidp.sim.tasks.towel_hanging import REST_HEIGHT, SLAT_HALF_THICKNESS


@pytest.fixture(scope="module")
def env():
    e = sim.make("towel_hanging")
    yield e
    e.close()


def test_start_state_is_free_and_hidden_mass_does_not_show(env):
    lo, hi = env.task.info.difficulty
    obs_lo, info = env.reset(seed=60000, options={"difficulty": lo})
    assert env.observation_space.contains(obs_lo) and obs_lo["object_state"].shape == (14,)
    assert not env.data.eq_active.any() and obs_lo["object_state"][12:14].tolist() == [0.0, 0.0]
    np.testing.assert_allclose(env.model.body_mass[env.task.slats].sum(), lo)
    assert obs_lo["object_state"][2] < REST_HEIGHT + 2 * SLAT_HALF_THICKNESS  # lying on its rest
    obs_hi, _ = env.reset(seed=60000, options={"difficulty": hi})
    for key in ("qpos", "qvel", "object_state"):
        np.testing.assert_allclose(obs_lo[key], obs_hi[key], atol=1e-12)
    assert not info["success"]


def test_towel_lies_on_the_table_not_through_it(env):
    for seed in (60013, 60014):
        env.reset(seed=seed)
        z = env.data.geom_xpos[env.task.slat_geoms][:, 2]
        assert z.min() > SLAT_HALF_THICKNESS - 0.002


def test_placement_ranges(env):
    towel, bar = [], []
    for s in range(60100, 60160):
        obs, _ = env.reset(seed=s)
        towel.append(obs["object_state"][:2])
        bar.append(obs["object_state"][9:11])
    t_span, b_span = np.ptp(towel, axis=0), np.ptp(bar, axis=0)
    assert sorted(t_span)[0] >= 0.08 and sorted(t_span)[1] >= 0.17
    assert (b_span >= 0.08).all()


def test_compatible_expert_grasps_from_the_table_and_hangs_the_towel(env):
    expert = sim.make_expert("towel_hanging", posture=0.0, seed=60000, style="steady")
    rec = run_episode(env, expert, 60000, until_done=True, options={"difficulty": 33.0})
    held = rec.object_state[:, 12:14]
    assert not held[0].any() and held.all(axis=1).any()  # not held at the start, both grasped later
    assert rec.success and not held[-1].any()


def test_open_grippers_touching_the_towel_never_grasp(env):
    """The expert's approach and press with the grippers kept open: touches, but no grasp."""
    obs, _ = env.reset(seed=60001)
    expert = sim.make_expert("towel_hanging", posture=0.0, seed=60001, style="steady")
    touched = False
    for _ in range(40):
        a = expert(obs)
        a[[6, 13]] = 1.0
        obs, *_ = env.step(a)
        touched |= any(g.touching(env.data) for g in env.task.grasps)
        assert obs["object_state"][12:14].tolist() == [0.0, 0.0]
    assert touched


def test_posture_is_a_torque_margin():
    """The flatter (incompatible) grip hangs a light towel and, with tenfold torque, the heaviest one;
    with the nominal limits it drops the heaviest towel, which the steep grip still hangs."""
    env = sim.make("towel_hanging")
    lo, hi = env.task.info.difficulty
    seed = 60606

    def run(e, p, m):
        expert = sim.make_expert("towel_hanging", posture=p, seed=seed, style="steady")
        return run_episode(e, expert, seed, until_done=True, options={"difficulty": m}).success

    assert run(env, 1.0, lo) and not run(env, 1.0, hi) and run(env, 0.0, hi)
    env.close()
    rescue = sim.make("towel_hanging", torque_scale=10.0)
    assert run(rescue, 1.0, hi)
    rescue.close()
