"""The guidance objective: squared affine-invariant distance between a robot's bimanual
ellipsoid at q and a target ellipsoid (ManiDP's G_B per configuration)."""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, Any, Literal

import torch

from manidp.spd.checks import check_spd
from manidp.spd.riemann import DistanceReference, distance_sq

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
    if kind == "bam":
        b = arm.bam(q, w=w)
    elif kind == "brm":
        b = arm.brm(q, w=w)
    else:
        raise ValueError(f"kind must be 'bam' or 'brm', got {kind!r}")
    b = b + _scaled_identity(eps, b.shape[-1])
    if isinstance(target, DistanceReference):
        return target.distance_sq(b, validate=False)
    target = check_spd(target, "target") if validate else target
    return distance_sq(b, target, validate=False)
