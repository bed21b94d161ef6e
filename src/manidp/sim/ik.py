"""Inverse kinematics of one arm of a DualArm by damped least squares, batched over targets.

Targets are world positions (..., 3) [m] and rotations (..., 3, 3) of the end-effector site.
The iteration is q <- q + J^T (J J^T + damping^2 I)^-1 [p* - p; log(R* R^T)], clamped to the
joint limits; it converges in a few dozen steps from a nearby start.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from manidp.errors import InvalidInputError
from manidp.robot import DualArm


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


def rotation_error(target: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
    """Axis-angle vector (..., 3) of target @ current^T (world frame)."""
    r = target @ current.mT
    cos = ((r.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1.0, 1.0)
    angle = torch.acos(cos)
    axis = torch.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1
    )
    scale = torch.where(
        angle > 1e-6, angle / (2 * torch.sin(angle).clamp_min(1e-12)), torch.full_like(angle, 0.5)
    )
    return axis * scale[..., None]


def solve_ik(
    arm: DualArm,
    side: int,
    position: torch.Tensor,
    rotation: torch.Tensor | None,
    q0: torch.Tensor,
    iterations: int = 300,
    damping: float = 0.02,
    tol: float = 1e-6,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Joint angles (..., n) of arm `side` (0 left, 1 right) reaching the targets, and the final
    error norms (...,) [m and rad combined]. `rotation` None solves for position only."""
    if side not in (0, 1):
        raise InvalidInputError(f"side must be 0 (left) or 1 (right), got {side}")
    n = arm.n_arm_joints
    q = q0.clone().to(torch.float64).expand(*position.shape[:-1], n).clone()
    lower, upper = arm.limits.lower[side], arm.limits.upper[side]
    rows = 6 if rotation is not None else 3
    eye = torch.eye(rows, dtype=torch.float64)
    other = torch.zeros_like(q)
    for _ in range(iterations):
        full = torch.cat([q, other], -1) if side == 0 else torch.cat([other, q], -1)
        rot, pos, jac = arm._kin(full)
        rot, pos, jac = rot[..., side, :, :], pos[..., side, :], jac[..., side, :rows, :]
        err = position - pos
        if rotation is not None:
            err = torch.cat([err, rotation_error(rotation, rot)], -1)
        if float(err.norm(dim=-1).max()) < tol:
            break
        step = jac.mT @ torch.linalg.solve(jac @ jac.mT + damping**2 * eye, err[..., None])
        q = torch.clamp(q + step.squeeze(-1), lower, upper)
    return q, err.norm(dim=-1)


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
