"""Task compatibility index (after Chiu 1988), normalised to [lambda_min / lambda_max, 1].

M is a velocity manipulability ellipsoid (e.g. BAM or BRM, 3x3). Along a unit task direction u
the velocity transmission ratio is (u^T M^-1 u)^-1/2 and, by duality, the force transmission
ratio is (u^T M u)^-1/2; the normalised per-direction index used here is
    kind "velocity" (speed along u matters):       1 / (lambda_max(M) u^T M^-1 u)
    kind "force"    (force / precision along u):   lambda_min(M) u^T M^-1 u
Both lie in [lambda_min / lambda_max, 1]: "velocity" is 1 along the major axis of M, "force"
along its minor axis (the major axis of the force ellipsoid M^-1). TCI is the weighted mean
over the task's directions (weights sum to 1).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from manidp.errors import InvalidInputError, ShapeError
from manidp.spd.checks import check_spd
from manidp.utils.tensor import as_float64

KINDS = ("velocity", "force")


def tci(m: Any, directions: Any, kinds: Sequence[str], weights: Any | None = None) -> torch.Tensor:
    """TCI of ellipsoids m (..., d, d) for k task directions (k, d) -> (...)."""
    m = check_spd(m, "M")
    u = as_float64(directions, "directions")
    d = m.shape[-1]
    if u.ndim != 2 or u.shape[-1] != d:
        raise ShapeError(f"directions must be (k, {d}), got {tuple(u.shape)}")
    if len(kinds) != u.shape[0] or any(k not in KINDS for k in kinds):
        raise InvalidInputError(
            f"kinds must list one of {KINDS} per direction ({u.shape[0]}), got {list(kinds)}"
        )
    norms = torch.linalg.norm(u, dim=-1, keepdim=True)
    if bool((norms < 1e-12).any()):
        raise InvalidInputError("task directions must be non-zero vectors")
    u = u / norms
    if weights is None:
        w = torch.full((u.shape[0],), 1.0 / u.shape[0], dtype=torch.float64)
    else:
        w = as_float64(weights, "weights")
        if w.shape != (u.shape[0],) or bool((w < 0).any()) or abs(float(w.sum()) - 1.0) > 1e-9:
            raise InvalidInputError(
                f"weights must be {u.shape[0]} non-negative numbers summing to 1, got {w.tolist()}"
            )
    eig = torch.linalg.eigvalsh(m)
    lam_min, lam_max = eig[..., :1], eig[..., -1:]
    quad = (u * torch.linalg.solve(m.unsqueeze(-3), u[..., None]).squeeze(-1)).sum(-1)  # (..., k): u^T M^-1 u
    is_force = torch.tensor([k == "force" for k in kinds])
    per_direction = torch.where(is_force, lam_min * quad, 1.0 / (lam_max * quad))
    return (per_direction * w).sum(-1)
