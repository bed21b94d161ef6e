"""Task compatibility indices (after Chiu 1988).

`tci`: the shape index of DESIGN, normalised to [lambda_min / lambda_max, 1].

M is a velocity manipulability ellipsoid (e.g. BAM or BRM, 3x3). Along a unit task direction u
the velocity transmission ratio is (u^T M^-1 u)^-1/2 and, by duality, the force transmission
ratio is (u^T M u)^-1/2; the normalised per-direction index used here is
    kind "velocity" (speed along u matters):       1 / (lambda_max(M) u^T M^-1 u)
    kind "force"    (force / precision along u):   lambda_min(M) u^T M^-1 u
Both lie in [lambda_min / lambda_max, 1]: "velocity" is 1 along the major axis of M, "force"
along its minor axis (the major axis of the force ellipsoid M^-1). TCI is the weighted mean
over the task's directions (weights sum to 1). It measures how well u lines up with the
ellipsoid's axes, not how much the arms can deliver along it.

`capacity_tci`: demand coverage from the physical transmission ratios (force capacity under the
joint torque limits, speed under the joint speed limits), sum_k w_k min(1, rho_k / d_k) for the
task's demands d_k: what the simulated tasks report, since there the torque limits decide success.
It saturates at 1 once every demand is covered, so it cannot tell a posture with twice the needed
force from one with just enough: `capacity_margin`, min_k rho_k / d_k (uncapped), does (> 1: every
demand covered with room to spare; < 1: some direction short by that factor).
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
    u = _unit_directions(directions, m.shape[-1], kinds)
    w = _direction_weights(weights, u.shape[0])
    eig = torch.linalg.eigvalsh(m)
    lam_min, lam_max = eig[..., :1], eig[..., -1:]
    quad = (u * torch.linalg.solve(m.unsqueeze(-3), u[..., None]).squeeze(-1)).sum(-1)  # (..., k): u^T M^-1 u
    is_force = torch.tensor([k == "force" for k in kinds])
    per_direction = torch.where(is_force, lam_min * quad, 1.0 / (lam_max * quad))
    return (per_direction * w).sum(-1)


def transmission_ratios(m_torque: Any, m_speed: Any, directions: Any, kinds: Sequence[str]) -> torch.Tensor:
    """Chiu's transmission ratios along k task directions (k, d) -> (..., k), in physical units.

    m_torque: (..., d, d) the ellipsoid with joint weights 1 / tau_max (J T^-2 J^T for one arm; e.g.
        `DualArm.bam(q, w="inverse_torque_limits")`): a force f along u needs joint torques within
        the limits' ellipsoid while |f| <= (u^T m_torque u)^-1/2 (N, a guaranteed capacity).
    m_speed: (..., d, d) the ellipsoid with the joint speed limits as weights (J S^2 J^T): the
        end-effector reaches (u^T m_speed^-1 u)^-1/2 along u (m/s).
    kinds pick per direction which of the two applies ("force" or "velocity").
    """
    m_t, m_s = check_spd(m_torque, "m_torque"), check_spd(m_speed, "m_speed")
    u = _unit_directions(directions, m_t.shape[-1], kinds)
    force = (u * (m_t.unsqueeze(-3) @ u[..., None]).squeeze(-1)).sum(-1).rsqrt()
    speed = (u * torch.linalg.solve(m_s.unsqueeze(-3), u[..., None]).squeeze(-1)).sum(-1).rsqrt()
    is_force = torch.tensor([k == "force" for k in kinds])
    return torch.where(is_force, force, speed)


def capacity_tci(ratios: Any, demands: Any, weights: Any | None = None) -> torch.Tensor:
    """Task compatibility as demand coverage: sum_k w_k min(1, rho_k / d_k), in [0, 1].

    ratios (..., k) from `transmission_ratios`; demands (k,) what the task needs along each
    direction (N for force, m/s for velocity). 1 means the posture's guaranteed capacity covers
    every demand; a posture that delivers half the needed force along a direction scores 0.5 there.
    """
    rho = as_float64(ratios, "ratios")
    d = as_float64(demands, "demands")
    if d.ndim != 1 or d.shape[0] != rho.shape[-1] or bool((d <= 0).any()):
        raise InvalidInputError(f"demands must be {rho.shape[-1]} positive values, got {d.tolist()}")
    w = _direction_weights(weights, d.shape[0])
    return ((rho / d).clamp(max=1.0) * w).sum(-1)


def capacity_margin(ratios: Any, demands: Any) -> torch.Tensor:
    """The worst direction's capacity over demand, min_k rho_k / d_k, uncapped: (..., k) -> (...).

    ratios from `transmission_ratios` (N or m/s per direction), demands (k,) positive in the same
    units. 1 means the weakest direction delivers exactly what the task needs there.
    """
    rho = as_float64(ratios, "ratios")
    d = as_float64(demands, "demands")
    if d.ndim != 1 or d.shape[0] != rho.shape[-1] or bool((d <= 0).any()):
        raise InvalidInputError(f"demands must be {rho.shape[-1]} positive values, got {d.tolist()}")
    return (rho / d).amin(-1)


def _unit_directions(directions: Any, d: int, kinds: Sequence[str]) -> torch.Tensor:
    u = as_float64(directions, "directions")
    if u.ndim != 2 or u.shape[-1] != d:
        raise ShapeError(f"directions must be (k, {d}), got {tuple(u.shape)}")
    if len(kinds) != u.shape[0] or any(k not in KINDS for k in kinds):
        raise InvalidInputError(
            f"kinds must list one of {KINDS} per direction ({u.shape[0]}), got {list(kinds)}"
        )
    norms = torch.linalg.norm(u, dim=-1, keepdim=True)
    if bool((norms < 1e-12).any()):
        raise InvalidInputError("task directions must be non-zero vectors")
    return u / norms


def _direction_weights(weights: Any | None, k: int) -> torch.Tensor:
    if weights is None:
        return torch.full((k,), 1.0 / k, dtype=torch.float64)
    w = as_float64(weights, "weights")
    if w.shape != (k,) or bool((w < 0).any()) or abs(float(w.sum()) - 1.0) > 1e-9:
        raise InvalidInputError(f"weights must be {k} non-negative numbers summing to 1, got {w.tolist()}")
    return w
