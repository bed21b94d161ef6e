"""Water pouring: both objects start free (the cup on the table, the bottle in its cradle), each hand
grasps its own by a closing grasp, the success test counts the spheres in a lifted cup, and the
posture fails through the torque limits (the rescue with tenfold limits pours)."""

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
    PITCH_KNOTS,
    WaterPouring,
    axis_rotation,
    pitch_of,
)

SEED = 60_000  # tuning seeds only


@pytest.fixture(scope="module")
def env():
    e = sim.make("water_pouring")
    yield e
    e.close()


def _local(data, body, points):
    rot = data.xmat[body].reshape(3, 3)
    return (points - data.xpos[body]) @ rot


def test_spheres_start_in_the_bottle_and_nothing_is_held(env):
    obs, info = env.reset(seed=SEED + 3)
    task, m, d = env.task, env.model, env.data
    assert obs["object_state"].shape == (13,) and obs["object_state"][12] == 0.0 and not info["success"]
    assert task.info.difficulty[0] <= info["difficulty"] <= task.info.difficulty[1]
    np.testing.assert_allclose(m.body_mass[task.sphere_bodies].sum(), info["difficulty"], rtol=1e-9)
    local = _local(d, task.bottle_body, d.xpos[task.sphere_bodies])
    assert (np.linalg.norm(local[:, :2], axis=1) < BOTTLE_INNER).all()
    assert (np.abs(local[:, 2]) < BOTTLE_HALF_LENGTH).all()
    assert not d.eq_active.any()  # no grasp at reset
    # doing nothing for a second: the bottle rests in its cradle, the cup on the table, no grasp
    start = obs["qpos"].copy()
    for _ in range(10):
        obs, _, _, _, info = env.step(start)
    local = _local(d, task.bottle_body, d.xpos[task.sphere_bodies])
    assert (np.linalg.norm(local[:, :2], axis=1) < BOTTLE_INNER).all() and not info["success"]
    assert not d.eq_active.any() and not task.cup_lifted(d)


def test_placement_ranges_and_hidden_fill(env):
    """The cup over 10 x 20 cm with yaw, the cradle over +-6 cm; the fill never shows."""
    cups, stands = [], []
    for k in range(40):
        env.reset(seed=SEED + 100 + k)
        cups.append(env.data.xpos[env.task.cup_body][:2].copy())
        stands.append(env.data.xpos[env.task.stand_body][:2].copy())
    cups, stands = np.array(cups), np.array(stands)
    span = cups.max(0) - cups.min(0)
    assert span[0] >= 0.08 and span[1] >= 0.17  # of a uniform 0.10 x 0.20 range, on 40 draws
    assert ((stands.max(0) - stands.min(0)) >= 0.09).all()
    lo, hi = WaterPouring.info.difficulty
    a, _ = env.reset(seed=SEED + 7, options={"difficulty": lo})
    b, _ = env.reset(seed=SEED + 7, options={"difficulty": hi})
    for key in ("qpos", "qvel", "object_state"):
        np.testing.assert_array_equal(a[key], b[key])


def test_posture_map_is_continuous_and_monotone():
    s = np.linspace(0.0, 1.0, 101)
    p = np.array([pitch_of(x) for x in s])
    assert p[0] == PITCH_KNOTS[0] and p[-1] == PITCH_KNOTS[-1]
    assert (np.diff(p) <= 0).all() and np.abs(np.diff(p)).max() < 0.05


def test_success_is_the_fraction_of_spheres_inside_a_lifted_cup(env):
    env.reset(seed=SEED + 4)
    task, m, d = env.task, env.model, env.data
    need = int(np.ceil(IN_CUP_FRACTION * N_SPHERES))
    adr = task.cup_qadr
    d.qpos[adr + 2] += 0.15  # the cup lifted
    mujoco.mj_kinematics(m, d)
    rot, centre = d.xmat[task.cup_body].reshape(3, 3), d.xpos[task.cup_body].copy()
    for k in range(N_SPHERES):
        angle = 2 * np.pi * k / N_SPHERES
        radial = 0.6 * CUP_INNER if k < need else 2.0 * CUP_INNER
        local = np.array([radial * np.cos(angle), radial * np.sin(angle), -0.5 * CUP_HALF_HEIGHT])
        a = task.sphere_qadr[k]
        d.qpos[a : a + 3] = centre + rot @ local
    mujoco.mj_kinematics(m, d)
    assert task.success(m, d) and task.object_state(m, d)[12] == pytest.approx(need / N_SPHERES)
    d.qpos[adr + 2] -= 0.15  # the same spheres in the cup standing on the table: not poured into a held cup
    for k in range(N_SPHERES):
        d.qpos[task.sphere_qadr[k] + 2] -= 0.15
    mujoco.mj_kinematics(m, d)
    assert not task.success(m, d)


def test_axis_rotation_is_a_rotation_about_its_axis():
    axis = np.array([0.0, -0.98, 0.2]) / np.linalg.norm([0.0, -0.98, 0.2])
    r = axis_rotation(axis, 0.7)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(r @ axis, axis, atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert np.trace(r) == pytest.approx(1 + 2 * np.cos(0.7))


def test_both_hands_grasp_and_the_compatible_expert_pours():
    e = sim.make("water_pouring")
    expert = sim.make_expert("water_pouring", "compatible", seed=SEED, style="steady")
    rec = run_episode(
        e, expert, SEED, until_done=True, options={"difficulty": WaterPouring.info.difficulty[1]}
    )
    assert rec.success and e.task.cup_grasp.active(e.data) and e.task.bottle_grasp.active(e.data)
    assert len(rec.action) <= WaterPouring.info.episode_steps


def test_level_grip_fails_through_the_torque_limits_and_pours_with_tenfold_limits():
    """The level grip cannot lift the heavy bottle; with tenfold torque limits it pours."""
    seed, task, fill = SEED + 1, "water_pouring", WaterPouring.info.difficulty[1]
    opts = {"difficulty": fill}
    weak = run_episode(
        sim.make(task), sim.make_expert(task, 1.0, seed=seed, style="steady"), seed, options=opts
    )
    strong_env = sim.make(task, torque_scale=10.0)
    strong = run_episode(
        strong_env, sim.make_expert(task, 1.0, seed=seed, style="steady"), seed, options=opts
    )
    assert not weak.success and weak.object_state[:, 5].max() < 0.3  # the bottle never rose
    assert strong.success and strong.object_state[:, 5].max() > 0.3


def test_random_walk_of_the_setpoints_does_not_pour(env):
    assert not _random_walk_pours(env, SEED + 7)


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


def test_capacity_tci_measures_the_right_arm_at_the_bottle_centre(env):
    """The bottle's weight loads the right arm alone, at the bottle's centre: the capacity is the
    force a unit of the right joints' torque-limit ellipsoid delivers there, i.e.
    1 / ||T_r^-1 J_r^T [u; c x u]|| for the world direction u and the centre's offset c from the
    site; the left arm's columns of J_rel play no part."""
    import torch

    from manidp.sim.tasks.water_pouring import GRIP_OFFSET

    obs, _ = env.reset(seed=SEED + 5)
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
        q = torch.from_numpy(e.reset(seed=SEED + 2)[0]["qpos"])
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
        obs, _ = e.reset(seed=SEED + 3)
        rng = np.random.default_rng(0)
        qs = obs["qpos"] + 0.1 * rng.standard_normal((4, 14))
        batch = e.transmission_ratios(qs).numpy()
        steps = np.stack([e.transmission_ratios(q).numpy() for q in qs])
        assert batch.shape == steps.shape == (4, len(e.task.info.directions))
        np.testing.assert_allclose(batch, steps, rtol=1e-12)
    finally:
        e.close()
