"""Matrix functions of symmetric matrices through one batched `eigh` (no per-matrix loops).

All functions take (..., d, d) float64 tensors and assume symmetric input (no validation here).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

EIGENVALUE_FLOOR = 1e-15
"""Eigenvalues are clamped to this before log / inverse square roots, so near-singular input
stays finite. SPD inputs in this project (ellipsoids of real arms) are many orders above it."""


def sym(x: torch.Tensor) -> torch.Tensor:
    """Symmetric part (x + x^T) / 2."""
    return 0.5 * (x + x.mT)


def apply_eigen(x: torch.Tensor, fn: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
    """V diag(fn(w)) V^T for the eigendecomposition x = V diag(w) V^T."""
    w, v = torch.linalg.eigh(x)
    return (v * fn(w).unsqueeze(-2)) @ v.mT


def logm(x: torch.Tensor) -> torch.Tensor:
    """Matrix logarithm of SPD matrices."""
    return apply_eigen(x, lambda w: torch.log(w.clamp_min(EIGENVALUE_FLOOR)))


def expm(x: torch.Tensor) -> torch.Tensor:
    """Matrix exponential of symmetric matrices."""
    return apply_eigen(x, torch.exp)


def sqrtm(x: torch.Tensor) -> torch.Tensor:
    """Principal square root of SPD matrices."""
    return apply_eigen(x, lambda w: torch.sqrt(w.clamp_min(EIGENVALUE_FLOOR)))


def sqrtm_and_invsqrtm(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(x^1/2, x^-1/2) from a single eigendecomposition."""
    w, v = torch.linalg.eigh(x)
    s = torch.sqrt(w.clamp_min(EIGENVALUE_FLOOR))
    return (v * s.unsqueeze(-2)) @ v.mT, (v * (1.0 / s).unsqueeze(-2)) @ v.mT


def powm(x: torch.Tensor, p: float) -> torch.Tensor:
    """x^p of SPD matrices."""
    return apply_eigen(x, lambda w: w.clamp_min(EIGENVALUE_FLOOR) ** p)


def nearest_spd(x: torch.Tensor, rel_floor: float = 1e-6) -> torch.Tensor:
    """Project symmetric matrices onto the SPD cone: eigenvalues clipped below at
    `rel_floor * max(|largest eigenvalue|, tiny)`. SPD matrices whose eigenvalues are all above
    the floor come back unchanged (up to rounding)."""
    w, v = torch.linalg.eigh(sym(x))
    floor = rel_floor * w.abs().amax(-1, keepdim=True).clamp_min(EIGENVALUE_FLOOR)
    return (v * torch.maximum(w, floor).unsqueeze(-2)) @ v.mT
