"""Inverse kinematics of one arm of a DualArm by damped least squares, batched over targets.

Targets are world positions (..., 3) [m] and rotations (..., 3, 3) of the end-effector site.
The iteration is q <- q + J^T (J J^T + damping^2 I)^-1 [p* - p; log(R* R^T)], clamped to the
joint limits; it converges in a few dozen steps from a nearby start.
"""

from __future__ import annotations

import torch

from manidp.errors import InvalidInputError
from manidp.robot.chain import single_chain_columns
from manidp.robot.dual_arm import DualArm

_AXIAL_ENTRIES = torch.tensor([7, 2, 3])


def rotation_error(target: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
    """Axis-angle vector (..., 3) of target @ current^T (world frame)."""
    r = target @ current.mT
    cos = ((r.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1.0, 1.0)
    angle = torch.acos(cos)
    # [r21 - r12, r02 - r20, r10 - r01]: entries 7, 2, 3 of r - r^T, in one gather
    axis = (r - r.mT).flatten(-2).index_select(-1, _AXIAL_ENTRIES)
    scale = torch.where(angle > 1e-6, angle / (2 * torch.sin(angle).clamp_min(1e-12)), 0.5)
    return axis * scale.unsqueeze(-1)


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
    inputs = (position, q0) if rotation is None else (position, rotation, q0)
    if not (torch.is_grad_enabled() and any(t.requires_grad for t in inputs)):
        return _solve_one_arm(arm, side, position, rotation, q, iterations, damping, tol, eye)
    other = torch.zeros_like(q)
    for _ in range(iterations):
        full = torch.cat([q, other], -1) if side == 0 else torch.cat([other, q], -1)
        rot, pos, jac = arm._kin(full)
        rot, pos, jac = rot[..., side, :, :], pos[..., side, :], jac[..., side, :rows, :]
        err = position - pos
        if rotation is not None:
            err = torch.cat([err, rotation_error(rotation, rot)], -1)
        if float(err.detach().norm(dim=-1).max()) < tol:
            break
        step = jac.mT @ torch.linalg.solve(jac @ jac.mT + damping**2 * eye, err[..., None])
        q = torch.clamp(q + step.squeeze(-1), lower, upper)
    return q, err.norm(dim=-1)


def _solve_one_arm(
    arm: DualArm,
    side: int,
    position: torch.Tensor,
    rotation: torch.Tensor | None,
    q: torch.Tensor,
    iterations: int,
    damping: float,
    tol: float,
    eye: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """`solve_ik`'s iteration when nothing needs a gradient: arm `side`'s chain alone (the other
    arm, held at zero, never entered the result) and no autograd bookkeeping. The same operations
    on the same values as the differentiable iteration, so the same numbers to the bit
    (tests/robot/test_ik.py); the expert's control steps spend most of their time here."""
    chain, rows = arm.chain, 3 if rotation is None else 6
    lower, upper = arm.limits.lower[side], arm.limits.upper[side]
    offset = arm.q_offset[side] if arm._has_offset else None
    damped = damping**2 * eye
    with torch.no_grad():
        for _ in range(iterations):
            z, v, rot, pos = single_chain_columns(chain, side, q if offset is None else q - offset)
            err = position - pos
            if rotation is not None:
                err = torch.cat([err, rotation_error(rotation, rot.contiguous())], -1)
            norm = err.norm(dim=-1)
            if float(norm.max()) < tol:
                break
            jac_t = torch.cat([v, z], -1)  # J^T (..., n, 6), as the differentiable path's jac.mT
            if rows == 3:
                jac_t = jac_t[..., :3]
            step = jac_t @ torch.linalg.solve(jac_t.mT @ jac_t + damped, err.unsqueeze(-1))
            q = torch.clamp(q + step.squeeze(-1), lower, upper)
    return q, norm
