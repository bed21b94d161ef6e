"""Velocity and force manipulability ellipsoids, BAM and BRM from Jacobians (batched, differentiable).

These formulas need only Jacobians and poses, so they live with the kinematics (DualArm uses
them) and `manidp.manipulability` re-exports them for users with their own kinematics.

Jacobians are geometric with rows [v; w] (linear velocity first), the reference point at the
end-effector, and all in one (world) frame unless a docstring says otherwise.
"""

from __future__ import annotations

from typing import Any, Literal

import torch

from manidp.errors import ShapeError
from manidp.robot.chain import skew
from manidp.utils.tensor import as_float64

Block = Literal["translational", "full"]


def _weights(w: Any | None, n: int) -> torch.Tensor | None:
    """Joint weighting W (n, n) or its diagonal (n,) -> (n, n), or None for identity."""
    if w is None:
        return None
    w = as_float64(w, "W")
    if w.shape == (n,):
        return torch.diag(w)
    if w.shape != (n, n):
        raise ShapeError(f"W must be (n,) or (n, n) with n = {n} joints, got {tuple(w.shape)}")
    return w


def _jacobian(jac: Any, name: str) -> torch.Tensor:
    jac = as_float64(jac, name)
    if jac.ndim < 2:
        raise ShapeError(f"{name} must be (..., rows, n_joints), got shape {tuple(jac.shape)}")
    return jac


def _block(m: torch.Tensor, block: Block) -> torch.Tensor:
    if block == "translational":
        return m[..., :3, :3]
    if block == "full":
        return m
    raise ValueError(f"block must be 'translational' or 'full', got {block!r}")


def velocity_ellipsoid(jac: Any, w: Any | None = None) -> torch.Tensor:
    """M_v = J W W^T J^T for J (..., r, n) -> (..., r, r)."""
    jac = _jacobian(jac, "J")
    ww = _weights(w, jac.shape[-1])
    jw = jac if ww is None else jac @ ww
    return jw @ jw.mT


def force_ellipsoid(jac: Any, w: Any | None = None) -> torch.Tensor:
    """M_f = (J (W W^T)^-1 J^T)^-1 for J (..., r, n) -> (..., r, r); J must have full row rank."""
    jac = _jacobian(jac, "J")
    ww = _weights(w, jac.shape[-1])
    inner = jac @ jac.mT if ww is None else jac @ torch.linalg.solve(ww @ ww.mT, jac.mT)
    return torch.linalg.inv(inner)


def grasp_matrix(p_left: Any, p_right: Any, p_object: Any) -> torch.Tensor:
    """G = [G_l G_r], G_i = [[I, 0], [S(r_i), I]], r_i = p_i - p_object (world frame): (..., 6, 12).

    Maps the two hands' wrenches [f; m] to the object wrench about `p_object`.
    """
    pl, pr, po = (
        as_float64(p_left, "p_left"),
        as_float64(p_right, "p_right"),
        as_float64(p_object, "p_object"),
    )
    for name, p in (("p_left", pl), ("p_right", pr), ("p_object", po)):
        if p.shape[-1:] != (3,):
            raise ShapeError(f"{name} must be (..., 3), got {tuple(p.shape)}")
    pl, pr, po = torch.broadcast_tensors(pl, pr, po)
    eye = torch.eye(3, dtype=torch.float64).expand(*po.shape[:-1], 3, 3)
    zero = torch.zeros_like(eye)

    def hand(r: torch.Tensor) -> torch.Tensor:
        return torch.cat([torch.cat([eye, zero], -1), torch.cat([skew(r), eye], -1)], -2)

    return torch.cat([hand(pl - po), hand(pr - po)], -1)


def bam(
    jac_left: Any,
    jac_right: Any,
    w_left: Any | None = None,
    w_right: Any | None = None,
    grasp: Any | None = None,
    block: Block = "translational",
) -> torch.Tensor:
    """Bimanual manipulability (BAM) of two arms holding one object: (G^+)^T J_e W W^T J_e^T G^+.

    jac_left, jac_right: (..., 6, n) world-frame Jacobians. `grasp` None uses the
    translational grasp matrix G = [I3 I3], for which BAM = (M_l + M_r) / 4 with the arms'
    translational velocity ellipsoids; otherwise a (..., 6, 12) matrix from `grasp_matrix`.
    Returns the 3x3 translational block (default) or, with a full grasp matrix, the 6x6 BAM.
    """
    jl, jr = _jacobian(jac_left, "J_l"), _jacobian(jac_right, "J_r")
    if grasp is None:
        return 0.25 * (
            velocity_ellipsoid(jl[..., :3, :], w_left) + velocity_ellipsoid(jr[..., :3, :], w_right)
        )
    g = as_float64(grasp, "grasp")
    if g.shape[-2:] != (6, 12):
        raise ShapeError(f"grasp must be a (..., 6, 12) grasp matrix, got {tuple(g.shape)}")
    wl, wr = _weights(w_left, jl.shape[-1]), _weights(w_right, jr.shape[-1])
    jwl = jl if wl is None else jl @ wl
    jwr = jr if wr is None else jr @ wr
    g_pinv = torch.linalg.pinv(g)  # (..., 12, 6)
    upper, lower = g_pinv[..., :6, :], g_pinv[..., 6:, :]
    a = jwl.mT @ upper  # (..., n_l, 6): the block-diagonal J_e^T G^+ without building J_e
    b = jwr.mT @ lower
    return _block(a.mT @ a + b.mT @ b, block)


def relative_jacobian(jac_left: Any, jac_right: Any, pose_left: Any, pose_right: Any) -> torch.Tensor:
    """Relative Jacobian of the right end-effector w.r.t. the left one (Jamisola & Roberts 2015).

    J_rel = [-Psi Lambda J_l, Lambda J_r] with Lambda = diag(R_2^T, R_2^T) and
    Psi = [[I, -S(2p23)], [0, I]], frame 2 the left end-effector, 3 the right one, 2p23 the
    right end-effector's position in frame 2. Inputs are world-frame Jacobians (..., 6, n) and
    world poses (..., 4, 4); with base-frame Jacobians J^(1), J^(4) this equals the paper's
    [-Psi Omega_l J^(1), Omega_r J^(4)]. Then J_rel @ [qd_l; qd_r] = [d/dt 2p23; 2w23].
    Returns (..., 6, n_l + n_r).
    """
    tl, tr = as_float64(pose_left, "pose_left"), as_float64(pose_right, "pose_right")
    return relative_jacobian_from(jac_left, jac_right, tl[..., :3, :3], tl[..., :3, 3], tr[..., :3, 3])


def relative_jacobian_from(
    jac_left: Any, jac_right: Any, rot_left: Any, p_left: Any, p_right: Any
) -> torch.Tensor:
    """`relative_jacobian` from the left end-effector's rotation (..., 3, 3) and both positions (..., 3)."""
    jl, jr = _jacobian(jac_left, "J_l"), _jacobian(jac_right, "J_r")
    r2t = as_float64(rot_left, "rot_left").mT
    diff = as_float64(p_right, "p_right") - as_float64(p_left, "p_left")
    p23 = (r2t @ diff[..., None]).squeeze(-1)
    left_v, left_w = r2t @ jl[..., :3, :], r2t @ jl[..., 3:, :]
    right = torch.cat([r2t @ jr[..., :3, :], r2t @ jr[..., 3:, :]], -2)
    left = torch.cat([left_v - skew(p23) @ left_w, left_w], -2)
    return torch.cat([-left, right], -1)


def brm(j_rel: Any, w: Any | None = None, block: Block = "translational") -> torch.Tensor:
    """Bimanual relative manipulability J_rel W W^T J_rel^T, in the left end-effector frame:
    its 3x3 translational block (default) or the full 6x6 matrix."""
    return _block(velocity_ellipsoid(j_rel, w), block)


def translational_bam(jac_left: Any, jac_right: Any, w_left: Any | None = None, w_right: Any | None = None):
    """BAM with G = [I3 I3]: (M_l + M_r) / 4 from the translational rows. (..., 3, 3)."""
    return bam(jac_left, jac_right, w_left, w_right)
