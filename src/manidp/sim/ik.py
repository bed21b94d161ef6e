"""Hand placement for the scripted experts: gripper rotations and force-commanded servo setpoints.

The damped-least-squares IK itself lives in `manidp.robot.ik` (policies use it too); `solve_ik`
and `rotation_error` are re-exported here.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from manidp.robot import DualArm
from manidp.robot.ik import rotation_error, solve_ik

__all__ = [
    "gripper_rotation",
    "place_hand",
    "rotation_error",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "solve_ik",
]


def rotation_y(angle: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack(
        [torch.stack([c, zero, s], -1), torch.stack([zero, one, zero], -1), torch.stack([-s, zero, c], -1)],
        -2,
    )


def rotation_z(angle: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack(
        [torch.stack([c, -s, zero], -1), torch.stack([s, c, zero], -1), torch.stack([zero, zero, one], -1)],
        -2,
    )


def rotation_x(angle: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack(
        [torch.stack([one, zero, zero], -1), torch.stack([zero, c, -s], -1), torch.stack([zero, s, c], -1)],
        -2,
    )


def gripper_rotation(side: int, yaw: torch.Tensor, pitch: torch.Tensor, roll: float = 0.0) -> torch.Tensor:
    """World rotation of a gripper pointing along azimuth `yaw` (in its base frame), tilted down by
    `pitch` (rad), for the ALOHA arms whose x axis at q = 0 points from the base to the centre."""
    base_yaw = torch.full_like(yaw, 0.0 if side == 0 else math.pi)
    r = rotation_z(base_yaw + yaw) @ rotation_y(pitch)
    return r @ rotation_x(torch.full_like(yaw, roll)) if roll else r


def place_hand(
    arm: DualArm,
    side: int,
    pad_centre: np.ndarray,
    pitch: float,
    q_start: torch.Tensor,
    pad_offset: float,
    wrench: np.ndarray | None = None,
    kp: tuple[float, ...] | None = None,
) -> torch.Tensor:
    """Servo setpoint (n,) of arm `side` putting its pad centre (world, m) at `pad_centre`, the gripper
    yawed toward it from the arm's first joint and pitched down by `pitch` (rad).

    `pad_offset` is the pad centre's distance in front of the end-effector site along the gripper's x.
    With `wrench` (6,) [N, N m] and the servo gains `kp`, the setpoint is offset by Kp^-1 J^T wrench, so
    that position servos pressing against a rigid object exert the joint torques of that wrench
    (until their torque limits cut them): a force command through position control.
    """
    base = (arm.chain.base[side] @ arm.chain.fixed[side, 0])[:3, 3].numpy()  # first joint
    rel = np.asarray(pad_centre) - base
    yaw = torch.tensor(np.arctan2(rel[1], rel[0]) - (0.0 if side == 0 else math.pi), dtype=torch.float64)
    rot = gripper_rotation(side, yaw, torch.tensor(pitch, dtype=torch.float64))
    site = torch.as_tensor(np.asarray(pad_centre), dtype=torch.float64) - pad_offset * rot[:, 0]
    q, _ = solve_ik(arm, side, site, rot, q_start)
    if wrench is not None:
        zeros = torch.zeros_like(q)
        jac = arm.jacobians(torch.cat([q, zeros] if side == 0 else [zeros, q]))[side]
        q = q + (jac.T @ torch.as_tensor(wrench, dtype=torch.float64)) / torch.tensor(kp, dtype=torch.float64)
    return q
