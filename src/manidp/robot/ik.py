"""Inverse kinematics of one arm of a DualArm by damped least squares, batched over targets.

Targets are world positions (..., 3) [m] and rotations (..., 3, 3) of the end-effector site.
The iteration is q <- q + J^T (J J^T + damping^2 I)^-1 [p* - p; log(R* R^T)], clamped to the
joint limits; it converges in a few dozen steps from a nearby start.
"""

from __future__ import annotations

import torch

from manidp.errors import InvalidInputError
from manidp.robot.dual_arm import DualArm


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
