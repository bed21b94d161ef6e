"""Velocity and force manipulability ellipsoids from Jacobians (batched, differentiable)."""

from __future__ import annotations

from typing import Any

import torch

from manidp.errors import ShapeError
from manidp.utils.tensor import as_float64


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


def velocity_ellipsoid(jac: Any, w: Any | None = None) -> torch.Tensor:
    """M_v = J W W^T J^T for J (..., r, n) -> (..., r, r)."""
    jac = as_float64(jac, "J")
    if jac.ndim < 2:
        raise ShapeError(f"J must be (..., rows, n_joints), got shape {tuple(jac.shape)}")
    ww = _weights(w, jac.shape[-1])
    jw = jac if ww is None else jac @ ww
    return jw @ jw.mT


def force_ellipsoid(jac: Any, w: Any | None = None) -> torch.Tensor:
    """M_f = (J (W W^T)^-1 J^T)^-1 for J (..., r, n) -> (..., r, r)."""
    jac = as_float64(jac, "J")
    ww = _weights(w, jac.shape[-1])
    if ww is None:
        inner = jac @ jac.mT
    else:
        inner = jac @ torch.linalg.solve(ww @ ww.mT, jac.mT)
    return torch.linalg.inv(inner)


def translational_bam(
    jac_left: Any, jac_right: Any, w_left: Any | None = None, w_right: Any | None = None
) -> torch.Tensor:
    """BAM with the translational grasp matrix G = [I3 I3]: (M_l + M_r) / 4 from the 3-row blocks.

    jac_left, jac_right: (..., 6 or 3, n) geometric Jacobians in one world frame, rows [v; w].
    Returns (..., 3, 3).
    """
    jl, jr = as_float64(jac_left, "J_l")[..., :3, :], as_float64(jac_right, "J_r")[..., :3, :]
    return 0.25 * (velocity_ellipsoid(jl, w_left) + velocity_ellipsoid(jr, w_right))
