"""Box lifting (v1): random placement with yaw, a mass that never shows in the observation, hand
headings that follow the box's yaw, a continuous posture map, and the torque limits deciding."""

import math

import numpy as np
import pytest
import torch

from manidp import sim
from manidp.robot import DualArm
from manidp.sim.ik import gripper_rotation
from manidp.sim.tasks.box_lifting import (
    HALF_SIZE,
    MASS_RANGE,
    PAD_RADIUS,
    PLACE_X,
    PLACE_Y,
    YAW_RANGE,
    BoxLifting,
    box_yaw,
    first_solution,
    place_pad,
    posture_pitch,
)


@pytest.fixture(scope="module")
def env():
    e = sim.make("box_lifting")
    yield e
    e.close()


def test_placement_covers_the_range_with_yaw_and_the_mass_is_hidden(env):
    xs, ys, yaws = [], [], []
    for seed in range(60000, 60060):
        obs, info = env.reset(seed=seed)
        o = obs["object_state"]
        xs.append(o[0]), ys.append(o[1]), yaws.append(box_yaw(o[3:7]))
        assert MASS_RANGE[0] <= info["difficulty"] <= MASS_RANGE[1]
        assert env.model.body_mass[env.task.body] == pytest.approx(info["difficulty"])
    assert np.ptp(xs) > 0.08 and np.ptp(ys) > 0.17 and np.ptp(yaws) > 1.6 * YAW_RANGE
    assert PLACE_X[0] - 0.01 < min(xs) and max(xs) < PLACE_X[1] + 0.01
    assert PLACE_Y[0] - 0.01 < min(ys) and max(ys) < PLACE_Y[1] + 0.01
    # the first observation is the same whatever the mass (it is applied after the settle)
    a, _ = env.reset(seed=60001, options={"difficulty": MASS_RANGE[0]})
    b, _ = env.reset(seed=60001, options={"difficulty": MASS_RANGE[1]})
    for key in ("qpos", "qvel", "object_state"):
        np.testing.assert_array_equal(a[key], b[key])


def test_box_yaw_reads_the_quaternion_and_folds_half_turns():
    for yaw in (-0.5, 0.0, 0.3):
        q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        assert box_yaw(q) == pytest.approx(yaw)
        turned = np.array([math.cos((yaw + math.pi) / 2), 0.0, 0.0, math.sin((yaw + math.pi) / 2)])
        assert box_yaw(turned) == pytest.approx(yaw)


def test_the_posture_map_is_continuous_and_monotone():
    s = np.linspace(0.0, 1.0, 201)
    p = np.array([posture_pitch(v) for v in s])
    assert np.all(np.diff(p) > 0) and np.max(np.abs(np.diff(p))) < 0.03


@pytest.mark.parametrize("corner", [(0, 0, -1), (0, 1, 1), (1, 0, 1), (1, 1, -1)])
def test_the_pads_face_the_yawed_box_at_the_corners_of_the_range(corner):
    """Both hands reach the faces of a box at the placement range's corners, at the extreme yaw,
    in the compatible and the incompatible posture, heading along the box's x axis."""
    arm = DualArm.aloha()
    x, y, yaw = PLACE_X[corner[0]], PLACE_Y[corner[1]], corner[2] * YAW_RANGE
    normal = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    for s in (0.0, 0.25, 0.75, 1.0):
        pitch = posture_pitch(s)
        for side, sign in ((0, -1.0), (1, 1.0)):
            pad = np.array([x, y, 0.34]) + sign * (HALF_SIZE[0] + 0.02) * normal
            q = first_solution(arm, side, pad, yaw, pitch)
            q = place_pad(arm, side, pad, yaw, pitch, q)
            full = torch.zeros(14, dtype=torch.float64)
            full[7 * side : 7 * side + 6] = torch.from_numpy(q)
            t = arm.fk(full)[side]
            rot = gripper_rotation(
                side, torch.tensor(yaw, dtype=torch.float64), torch.tensor(pitch, dtype=torch.float64)
            )
            site = torch.from_numpy(pad) - 1.5 * PAD_RADIUS * rot[:, 0]
            assert float((t[:3, 3] - site).norm()) < 2e-3
            assert float((t[:3, :3] - rot).abs().max()) < 2e-2


def test_no_weld_and_the_box_is_loose(env):
    env.reset(seed=60002)
    assert env.model.neq == 0 or not env.data.eq_active.any()
    assert "box" in BoxLifting.info.loose_objects and BoxLifting.info.yaw_range >= math.radians(30) - 1e-9


@pytest.mark.slow
def test_compatible_lifts_the_heaviest_box_and_incompatible_does_not(env):
    from manidp.sim.experts import make_expert
    from manidp.sim.rollout import run_episode

    heavy = {"difficulty": MASS_RANGE[1]}
    rec = run_episode(env, make_expert("box_lifting", 0.0, 60003, style="steady"), 60003, True, options=heavy)
    assert rec.success
    rec = run_episode(env, make_expert("box_lifting", 1.0, 60003, style="steady"), 60003, True, options=heavy)
    assert not rec.success
    rescue = sim.make("box_lifting", torque_scale=10.0)
    rec = run_episode(
        rescue, make_expert("box_lifting", 1.0, 60003, style="steady"), 60003, True, options=heavy
    )
    assert rec.success


def test_steep_hands_keep_the_wrist_unflipped():
    """The first solution's wrist is bent down with the forearm roll near 0 (not its flipped
    twin, roll near pi), for both arms at a yawed placement, and the lift keeps the branch."""
    arm = DualArm.aloha()
    yaw = math.radians(12.0)
    normal = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    for pitch in (0.9, 1.05):
        for side, sign in ((0, -1.0), (1, 1.0)):
            q = None
            for lift in (0.0, 0.05, 0.11):
                pad = np.array([-0.02, 0.595, 0.34 + lift]) + sign * (HALF_SIZE[0] + 0.03) * normal
                q = (
                    first_solution(arm, side, pad, yaw, pitch)
                    if q is None
                    else place_pad(arm, side, pad, yaw, pitch, q)
                )
                assert abs(q[3]) < 1.2 and q[4] > 0.5
