"""The guidance objective: squared affine-invariant distance between a robot's bimanual
ellipsoid at q and a target ellipsoid (ManiDP's G_B per configuration)."""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, Any, Literal

import torch

from manidp.robot.chain import chain_columns, chain_vjp
from manidp.spd.functions import EIGENVALUE_FLOOR, sym
from manidp.spd.riemann import DistanceReference

if TYPE_CHECKING:
    from manidp.robot.dual_arm import DualArm

Kind = Literal["bam", "brm"]

COST_EPS = 1e-6
"""eps * I is added to the robot's ellipsoid (units of the ellipsoid, m^2/s^2 for unit joint
speeds) so that the cost and its gradient stay finite at singular (stretched) postures."""


@lru_cache(maxsize=8)
def _scaled_identity(eps: float, d: int) -> torch.Tensor:
    return eps * torch.eye(d, dtype=torch.float64)


def manipulability_cost(
    arm: DualArm,
    q: Any,
    target: Any,
    kind: Kind = "bam",
    w: Any | None = None,
    eps: float = COST_EPS,
    validate: bool = True,
) -> torch.Tensor:
    """d^2(B(q) + eps I, target) for q (..., 14) or (..., 12) and target (..., 3, 3) SPD -> (...).

    `target` may also be a `manidp.spd.DistanceReference`, prepared once for many calls (the
    guidance's 10 denoising steps share one target profile).

    B is the translational BAM (kind "bam") or BRM (kind "brm") of `arm`; differentiable with
    respect to q (pass a tensor with requires_grad). `validate=False` skips the SPD check of
    `target` (for inner loops whose targets come from SPD-GMR and are SPD by construction).
    """
    if kind not in ("bam", "brm"):
        raise ValueError(f"kind must be 'bam' or 'brm', got {kind!r}")
    if isinstance(target, DistanceReference):
        reference = target
    else:
        reference = DistanceReference(target, validate=validate)
    if w is not None and not isinstance(w, str) and torch.as_tensor(w).ndim == 2:
        # full joint weightings: autograd through the general formulas
        b = arm.bam(q, w=w) if kind == "bam" else arm.brm(q, w=w)
        return reference.distance_sq(b + _scaled_identity(eps, b.shape[-1]), validate=False)
    wd = arm._diagonal_weights(w)
    return _FusedCost.apply(arm.arm_joints(q), arm, reference.chol_inv, kind, wd, eps)


def manipulability_cost_and_grad(
    arm: DualArm,
    q: Any,
    target: Any,
    kind: Kind = "bam",
    w: Any | None = None,
    eps: float = COST_EPS,
    validate: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """`manipulability_cost` (...) and its gradient in q (..., q's width), without autograd.

    The gradient is zero for the grippers (14-value layout). For the inner loop of guided sampling,
    where building an autograd graph would cost as much as the cost itself. Diagonal weightings only.
    `validate=False` skips the checks of `target` and of q's finiteness.
    """
    if kind not in ("bam", "brm"):
        raise ValueError(f"kind must be 'bam' or 'brm', got {kind!r}")
    reference = (
        target if isinstance(target, DistanceReference) else DistanceReference(target, validate=validate)
    )
    q = torch.as_tensor(q, dtype=torch.float64)
    qa = arm.arm_joints(q, validate=validate)
    value, grad_arm = _cost_and_grad(arm, qa, reference.chol_inv, kind, arm._diagonal_weights(w), eps, True)
    grad_arm = grad_arm.flatten(-2)
    if q.shape[-1] == grad_arm.shape[-1]:
        return value, grad_arm
    grad = torch.zeros((*grad_arm.shape[:-1], q.shape[-1]), dtype=grad_arm.dtype)
    return value, grad.index_copy_(-1, arm._arm_index, grad_arm)


def _cost_and_grad(
    arm: DualArm,
    qa: torch.Tensor,
    chol_inv: torch.Tensor,
    kind: str,
    w: torch.Tensor | None,
    eps: float,
    need_grad: bool,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """d^2(B(q) + eps I, L L^T) and its gradient in the arm joints qa (..., 2, n), by hand.

    BAM = 1/4 sum_arms V_a^T V_a with V the (n, 3) rows of weighted linear Jacobian columns.
    BRM = R^T (A^T A + V_r^T V_r) R with rows a_i = v_l,i + z_l,i x p, p = p_r - p_l, R the
    left end-effector rotation (the translational rows of the relative Jacobian).
    With G = dd^2/dB = L^-T V diag(2 log(lam) / lam) V^T L^-1 the gradients in the columns follow
    by the product rule, and `chain_vjp` takes them to the joints.
    """
    z, v, rot, pos = chain_columns(arm.chain, qa)  # (..., 2, n, 3), ..., (..., 2, 3, 3), (..., 2, 3)
    vw, zw = (v, z) if w is None else (v * w[..., None], z * w[..., None])
    if kind == "bam":
        b = 0.25 * (vw.mT @ vw).sum(-3)
    else:
        p = pos[..., 1, :] - pos[..., 0, :]
        a = vw[..., 0, :, :] + torch.linalg.cross(zw[..., 0, :, :], p[..., None, :], dim=-1)
        vr = vw[..., 1, :, :]
        x = a.mT @ a + vr.mT @ vr
        r2 = rot[..., 0, :, :]
        b = r2.mT @ x @ r2
    b = b + _scaled_identity(eps, 3)
    lam, vec = torch.linalg.eigh(sym(chol_inv @ b @ chol_inv.mT))
    log_lam = torch.log(lam.clamp_min(EIGENVALUE_FLOOR))
    value = log_lam.square().sum(-1)
    if not need_grad:
        return value, None
    u = vec.mT @ chol_inv
    g_b = (u.mT * (2.0 * log_lam / lam.clamp_min(EIGENVALUE_FLOOR)).unsqueeze(-2)) @ u  # (..., 3, 3)
    if kind == "bam":
        g_vw = 0.5 * vw @ g_b[..., None, :, :]
        g_v = g_vw if w is None else g_vw * w[..., None]
        return value, chain_vjp(z, v, rot, g_v=g_v)
    g_x = r2 @ g_b @ r2.mT
    g_r2 = 2.0 * x @ r2 @ g_b
    g_a = 2.0 * a @ g_x
    g_vr = 2.0 * vr @ g_x
    g_zl = torch.linalg.cross(p[..., None, :], g_a, dim=-1)  # d/dz_i of <g_a_i, z_i x p>
    g_p = torch.linalg.cross(g_a, zw[..., 0, :, :], dim=-1).sum(-2)
    g_v = torch.stack([g_a, g_vr], -3)
    g_z = torch.stack([g_zl, torch.zeros_like(g_zl)], -3)
    if w is not None:
        g_v, g_z = g_v * w[..., None], g_z * w[..., None]
    g_pos = torch.stack([-g_p, g_p], -2)
    g_rot = torch.stack([g_r2, torch.zeros_like(g_r2)], -3)
    return value, chain_vjp(z, v, rot, g_rot=g_rot, g_pos=g_pos, g_v=g_v, g_z=g_z)


class _FusedCost(torch.autograd.Function):
    """The cost with its gradient computed in the forward pass (the guidance always needs both)."""

    @staticmethod
    def forward(ctx, qa, arm, chol_inv, kind, w, eps):  # type: ignore[override]
        value, grad = _cost_and_grad(arm, qa, chol_inv, kind, w, eps, need_grad=ctx.needs_input_grad[0])
        ctx.save_for_backward(grad if grad is not None else torch.empty(0))
        return value

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out):  # type: ignore[override]
        (grad,) = ctx.saved_tensors
        return grad_out[..., None, None] * grad, None, None, None, None, None
