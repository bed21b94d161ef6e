"""Water pouring: the spheres start in the bottle, the success test counts the spheres in the cup, and
the posture fails through the torque limits (the rescue with tenfold limits pours)."""

import mujoco
import numpy as np
import pytest

from manidp import sim
from manidp.sim.rollout import run_episode
from manidp.sim.tasks.water_pouring import (
    BOTTLE_HALF_LENGTH,
    BOTTLE_INNER,
    CUP_HALF_HEIGHT,
    CUP_INNER,
    IN_CUP_FRACTION,
    N_SPHERES,
    WaterPouring,
    axis_rotation,
)


@pytest.fixture(scope="module")
def env():
    e = sim.make("water_pouring")
    yield e
    e.close()


def _local(data, body, points):
    rot = data.xmat[body].reshape(3, 3)
    return (points - data.xpos[body]) @ rot


def test_spheres_start_in_the_bottle_and_the_hands_hold_the_objects(env):
    obs, info = env.reset(seed=3)
    task, d = env.task, env.data
    assert obs["object_state"].shape == (10,) and obs["object_state"][9] == 0.0 and not info["success"]
    assert task.info.difficulty[0] <= info["difficulty"] <= task.info.difficulty[1]
    np.testing.assert_allclose(env.model.body_mass[task.sphere_bodies].sum(), info["difficulty"], rtol=1e-9)
    local = _local(d, task.bottle_body, d.xpos[task.sphere_bodies])
    assert (np.linalg.norm(local[:, :2], axis=1) < BOTTLE_INNER).all()
    assert (np.abs(local[:, 2]) < BOTTLE_HALF_LENGTH).all()
    # doing nothing for a second: the bottle rests on its stand, the spheres stay in it
    home = obs["qpos"].copy()
    for _ in range(10):
        obs, _, _, _, info = env.step(home)
    local = _local(d, task.bottle_body, d.xpos[task.sphere_bodies])
    assert (np.linalg.norm(local[:, :2], axis=1) < BOTTLE_INNER).all() and not info["success"]
    # the bottle and the cup are rigid parts of the hands: their poses follow the grippers exactly
    holds = ((task.bottle_body, "vx300s_right/gripper_link"), (task.cup_body, "vx300s_left/gripper_link"))
    for body, grip in holds:
        g = env.model.body(grip).id
        rel = d.xmat[g].reshape(3, 3).T @ (d.xpos[body] - d.xpos[g])
        np.testing.assert_allclose(rel, env.model.body_pos[body], atol=1e-9)


def test_success_is_the_fraction_of_spheres_inside_the_cup(env):
    env.reset(seed=4)
    task, m, d = env.task, env.model, env.data
    need = int(np.ceil(IN_CUP_FRACTION * N_SPHERES))
    rot, centre = d.xmat[task.cup_body].reshape(3, 3), d.xpos[task.cup_body].copy()
    for k in range(N_SPHERES):
        angle = 2 * np.pi * k / N_SPHERES
        inside = k < need
        radial = 0.6 * CUP_INNER if inside else 2.0 * CUP_INNER
        local = np.array([radial * np.cos(angle), radial * np.sin(angle), -0.5 * CUP_HALF_HEIGHT])
        adr = task.sphere_qadr[k]
        d.qpos[adr : adr + 3] = centre + rot @ local
    mujoco.mj_kinematics(m, d)
    assert task.success(m, d) and task.object_state(m, d)[9] == pytest.approx(need / N_SPHERES)
    adr = task.sphere_qadr[0]  # one fewer inside: above the rim
    d.qpos[adr : adr + 3] = centre + rot @ np.array([0.0, 0.0, 1.5 * CUP_HALF_HEIGHT])
    mujoco.mj_kinematics(m, d)
    assert not task.success(m, d)


def test_axis_rotation_is_a_rotation_about_its_axis():
    axis = np.array([0.0, -0.98, 0.2]) / np.linalg.norm([0.0, -0.98, 0.2])
    r = axis_rotation(axis, 0.7)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(r @ axis, axis, atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert np.trace(r) == pytest.approx(1 + 2 * np.cos(0.7))


def test_steep_posture_fails_through_the_torque_limits():
    """Seed 10000: the level grip cannot lift the filled bottle; with tenfold torque limits it pours."""
    seed, task = 10_000, "water_pouring"
    weak = run_episode(sim.make(task), sim.make_expert(task, "incompatible", seed=seed), seed)
    strong_env = sim.make(task, torque_scale=10.0)
    strong = run_episode(strong_env, sim.make_expert(task, "incompatible", seed=seed), seed)
    assert not weak.success and weak.object_state[40, 5] < 0.25  # the bottle stayed down by its stand
    assert strong.success and strong.object_state[40, 5] > 0.3


def test_random_walk_of_the_setpoints_does_not_pour(env):
    assert not _random_walk_pours(env, 10_007)


def _random_walk_pours(env, seed: int) -> bool:
    """Normal steps of 0.05 rad per control step on the setpoints from the start posture, grippers
    clipped to [0, 1], seeded per episode."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    action = obs["qpos"].copy()
    for _ in range(WaterPouring.info.episode_steps):
        action = action + rng.normal(0.0, 0.05, 14)
        action[[6, 13]] = np.clip(action[[6, 13]], 0.0, 1.0)
        obs, _, _, _, info = env.step(action)
    return bool(info["success"])


@pytest.mark.slow
def test_rescue_and_random_walk_on_50_seeds():
    seeds = range(10_000, 10_050)
    strong = sim.make("water_pouring", torque_scale=10.0)
    experts = {s: sim.make_expert("water_pouring", "incompatible", seed=s) for s in seeds}
    rescued = [run_episode(strong, experts[s], s).success for s in seeds]
    assert np.mean(rescued) >= 0.8
    env = sim.make("water_pouring")
    assert not any(_random_walk_pours(env, s) for s in seeds)


def test_capacity_tci_measures_the_right_arm_at_the_bottle_centre(env):
    """The bottle's weight loads the right arm alone, at the bottle's centre: the capacity is the
    force a unit of the right joints' torque-limit ellipsoid delivers there, i.e.
    1 / ||T_r^-1 J_r^T [u; c x u]|| for the world direction u and the centre's offset c from the
    site; the left arm's columns of J_rel play no part."""
    import torch

    from manidp.sim.tasks.water_pouring import GRIP_OFFSET

    obs, _ = env.reset(seed=5)
    moved = obs["qpos"].copy()
    moved[:6] += 0.2  # another left posture: only the left frame (the direction's frame) changes
    for qpos in (obs["qpos"], moved):
        q = torch.from_numpy(qpos)
        (t_l, t_r), (_, j_r) = env.arm.fk(q), env.arm.jacobians(q)
        u = t_l[:3, :3] @ torch.tensor(env.task.info.directions[0], dtype=torch.float64)
        c = t_r[:3, :3] @ torch.tensor([GRIP_OFFSET, 0.0, 0.0], dtype=torch.float64)
        tau = j_r.T @ torch.cat([u, torch.linalg.cross(c, u)])
        expected = 1.0 / torch.linalg.norm(tau / env.arm.limits.torque[1])
        np.testing.assert_allclose(float(env.transmission_ratios(qpos)[0]), float(expected), rtol=1e-9)


def test_a_relative_load_at_the_site_is_the_whole_brm():
    """load "relative" with the load point at the site gives DualArm.brm (charger plugging declares it)."""
    import torch

    e = sim.make("charger_plugging")
    try:
        q = torch.from_numpy(e.reset(seed=2)[0]["qpos"])
        for w in ("inverse_torque_limits", "speed_limits"):
            np.testing.assert_allclose(e._loaded_brm(q, w), e.arm.brm(q, w=w), rtol=1e-10, atol=1e-14)
    finally:
        e.close()


def test_task_info_refuses_a_bad_load():
    from dataclasses import replace

    from manidp.errors import InvalidInputError

    info = WaterPouring.info
    with pytest.raises(InvalidInputError, match="load must be one of"):
        replace(info, load="left")
    with pytest.raises(InvalidInputError, match="load_point must be 3 finite"):
        replace(info, load_point=(0.1, 0.0))
    with pytest.raises(InvalidInputError, match="apply to BRM tasks"):
        replace(info, representation="bam")


@pytest.mark.parametrize("task", ["water_pouring", "charger_plugging", "box_lifting"])
def test_transmission_ratios_of_a_batch_are_the_steps_ratios(task):
    """Evaluation asks for the ratios of all pushing steps at once, (T, 14) -> (T, k): the same as
    one step at a time (water pouring's loaded BRM once broke on a batch)."""
    e = sim.make(task)
    try:
        obs, _ = e.reset(seed=3)
        rng = np.random.default_rng(0)
        qs = obs["qpos"] + 0.1 * rng.standard_normal((4, 14))
        batch = e.transmission_ratios(qs).numpy()
        steps = np.stack([e.transmission_ratios(q).numpy() for q in qs])
        assert batch.shape == steps.shape == (4, len(e.task.info.directions))
        np.testing.assert_allclose(batch, steps, rtol=1e-12)
    finally:
        e.close()
