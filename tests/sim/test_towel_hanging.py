"""Towel hanging: the grasp (held from the start, released for good by opening), and the mechanism:
the level expert fails for want of elbow torque, and succeeds once the torque limits are raised."""

import numpy as np
import pytest

from manidp import sim
from manidp.sim.rollout import run_episode
from manidp.sim.tasks.towel_hanging import BAR_RADIUS, START_Z


@pytest.fixture(scope="module")
def env():
    e = sim.make("towel_hanging")
    yield e
    e.close()


def test_spaces_and_start_state(env):
    obs, info = env.reset(seed=5)
    assert env.observation_space.contains(obs) and obs["object_state"].shape == (11,)
    np.testing.assert_allclose(obs["bme"], env.arm.bam(obs["qpos"]).numpy())
    lo, hi = env.task.info.difficulty
    assert lo <= info["difficulty"] <= hi and not info["success"]
    np.testing.assert_allclose(env.model.body_mass[env.task.slats].sum(), info["difficulty"])
    assert obs["object_state"][9:11].tolist() == [1.0, 1.0]  # both corners held at the start
    # the top edge hangs between the two grasp points (the points between the fingers)
    grasp = [env.data.site_xpos[env.model.site(f"{s}/ee").id] for s in ("left", "right")]
    np.testing.assert_allclose(obs["object_state"][:3], np.mean(grasp, axis=0), atol=5e-3)


def test_grasp_holds_releases_on_opening_and_never_reengages_on_touch(env):
    obs, _ = env.reset(seed=1)
    hold = obs["qpos"].copy()
    hold[[6, 13]] = 0.0
    lifted = hold.copy()
    lifted[[1, 8]] -= 0.15  # shoulders back: the hands rise and carry the towel's top edge up
    for _ in range(10):
        obs, *_ = env.step(lifted)
    assert obs["object_state"][9:11].tolist() == [1.0, 1.0] and obs["object_state"][2] > START_Z + 0.02
    opened = lifted.copy()
    opened[13] = 1.0  # right gripper opens: its corner is released, the left one still held
    obs, *_ = env.step(opened)
    assert obs["object_state"][9:11].tolist() == [1.0, 0.0]
    opened[6] = 1.0
    obs, *_ = env.step(opened)
    assert obs["object_state"][9:11].tolist() == [0.0, 0.0]
    # open grippers pressed down onto the fallen towel, then closed on it: no grasp comes back
    touched = False
    for k in range(25):
        a = hold.copy()
        a[[1, 8]] += 0.01 * k  # shoulders forward: the hands sink onto the towel lying below them
        a[[6, 13]] = 1.0 if k < 15 else 0.0
        obs, _, _, _, info = env.step(a)
        pads = {env.model.geom(f"{s}/pad").id for s in ("left", "right")}
        slats = set(env.task.slat_geoms.tolist())
        touched |= any(
            {c.geom1, c.geom2} & pads and {c.geom1, c.geom2} & slats
            for c in env.data.contact[: env.data.ncon]
        )
        assert obs["object_state"][9:11].tolist() == [0.0, 0.0] and not info["success"]
    assert touched  # the pads did touch the towel


def test_success_needs_the_towel_over_the_bar(env):
    rec = run_episode(env, sim.make_expert("towel_hanging", posture=0.0, seed=2), seed=2)
    assert rec.success
    d, t = env.data, env.task
    pos = d.geom_xpos[t.slat_geoms]
    assert (pos[:, 1] < t.bar[1]).any() and (pos[:, 1] > t.bar[1]).any()
    assert t._com(env.model, d)[2] < t.bar[2] + BAR_RADIUS
    assert rec.object_state[-1][9:11].tolist() == [0.0, 0.0]


@pytest.mark.parametrize("seed", [0, 3])
def test_level_expert_is_rescued_by_tenfold_torque(seed):
    rescue = sim.make("towel_hanging", torque_scale=10.0)
    rec = run_episode(rescue, sim.make_expert("towel_hanging", posture=1.0, seed=seed), seed)
    rescue.close()
    assert rec.success


@pytest.mark.slow
def test_capacity_rescue_on_50_seeds():
    rescue = sim.make("towel_hanging", torque_scale=10.0)
    wins = [
        run_episode(
            rescue, sim.make_expert("towel_hanging", "incompatible", seed=10_000 + i), 10_000 + i
        ).success
        for i in range(50)
    ]
    rescue.close()
    assert np.mean(wins) >= 0.8
