"""Validation of symmetric and SPD matrix inputs, with messages that name the problem."""

from __future__ import annotations

from typing import Any

import torch

from manidp.errors import NotSPDError, ShapeError
from manidp.utils.tensor import as_float64

SYMMETRY_RTOL = 1e-8


def _index_of_first(mask: torch.Tensor) -> str:
    """'[i, j]' of the first True entry of a batch mask, '' for an unbatched input."""
    if mask.ndim == 0:
        return ""
    idx = torch.nonzero(mask)[0].tolist()
    return "[" + ", ".join(str(i) for i in idx) + "]"


def check_square(x: Any, name: str = "matrix") -> torch.Tensor:
    """Return `x` as float64 (..., d, d); raise ShapeError unless it is a batch of square matrices."""
    x = as_float64(x, name)
    if x.ndim < 2 or x.shape[-1] != x.shape[-2]:
        raise ShapeError(f"{name} must be a (..., d, d) batch of square matrices, got shape {tuple(x.shape)}")
    if x.shape[-1] == 0:
        raise ShapeError(f"{name} must have d >= 1, got shape {tuple(x.shape)}")
    return x


def check_symmetric(x: Any, name: str = "matrix", rtol: float = SYMMETRY_RTOL) -> torch.Tensor:
    """Return `x` as float64; raise unless every matrix is finite and symmetric (relative tolerance)."""
    x = check_square(x, name)
    finite = torch.isfinite(x).all(dim=(-2, -1))
    if not bool(finite.all()):
        raise NotSPDError(f"{name}{_index_of_first(~finite)} contains NaN or inf; expected finite entries")
    with torch.no_grad():
        scale = x.abs().amax(dim=(-2, -1)).clamp_min(1.0)
        asym = (x - x.mT).abs().amax(dim=(-2, -1))
        bad = asym > rtol * scale
    if bool(bad.any()):
        where = _index_of_first(bad)
        worst = float(asym.max())
        raise NotSPDError(
            f"{name}{where} is not symmetric (largest |x - x^T| entry {worst:.3g}); "
            "expected a symmetric matrix"
        )
    return x


def check_spd(x: Any, name: str = "matrix", rtol: float = SYMMETRY_RTOL) -> torch.Tensor:
    """Return `x` as a float64 tensor after checking it is a batch of SPD matrices.

    Raises `ShapeError` (not square) or `NotSPDError` (NaN/inf, not symmetric, not positive
    definite); the message names `name`, the index of the first offending matrix and the reason.
    """
    x = check_symmetric(x, name, rtol)
    with torch.no_grad():
        _, info = torch.linalg.cholesky_ex(0.5 * (x + x.mT))
        bad = info > 0
    if bool(bad.any()):
        where = _index_of_first(bad)
        sub = x[tuple(torch.nonzero(bad)[0].tolist())] if bad.ndim else x
        lam = float(torch.linalg.eigvalsh(0.5 * (sub + sub.mT)).min())
        raise NotSPDError(
            f"{name}{where} is not positive definite (smallest eigenvalue {lam:.3g}); "
            "expected a symmetric positive-definite matrix"
        )
    return x


def is_spd(x: Any) -> torch.Tensor:
    """Boolean mask (...,) of which matrices in a (..., d, d) batch are symmetric positive-definite."""
    x = check_square(x, "matrix")
    finite = torch.isfinite(x).all(dim=(-2, -1))
    x = torch.where(finite[..., None, None], x, torch.eye(x.shape[-1], dtype=x.dtype))
    scale = x.abs().amax(dim=(-2, -1)).clamp_min(1.0)
    sym = (x - x.mT).abs().amax(dim=(-2, -1)) <= SYMMETRY_RTOL * scale
    _, info = torch.linalg.cholesky_ex(0.5 * (x + x.mT))
    return finite & sym & (info == 0)
