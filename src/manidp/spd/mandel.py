"""Mandel (Kelvin) vectorisation of symmetric matrices, and plain half-vectorisation.

Order, for a d x d symmetric matrix X and m = d (d + 1) / 2:
    mandel(X) = [X_00, X_11, ..., X_(d-1)(d-1),  sqrt(2) X_ij for i < j in row-major order]
e.g. for d = 3: [X00, X11, X22, sqrt2 X01, sqrt2 X02, sqrt2 X12].
The map is an isometry: mandel(U) . mandel(V) == trace(U V).
`vech` uses the same order without the sqrt(2) factor.
"""

from __future__ import annotations

import math
from functools import lru_cache

import torch

from manidp.errors import ShapeError

SQRT2 = math.sqrt(2.0)


@lru_cache(maxsize=16)
def _indices(d: int) -> tuple[torch.Tensor, torch.Tensor]:
    diag = torch.arange(d)
    iu = torch.triu_indices(d, d, offset=1)
    rows = torch.cat([diag, iu[0]])
    cols = torch.cat([diag, iu[1]])
    return rows, cols


def dim_from_size(m: int, name: str = "vector") -> int:
    """d such that d (d + 1) / 2 == m; raise ShapeError if there is none."""
    d = round((math.sqrt(8 * m + 1) - 1) / 2)
    if d < 1 or d * (d + 1) // 2 != m:
        raise ShapeError(f"{name} has length {m}, which is not d(d+1)/2 for any d (3 for 2x2, 6 for 3x3)")
    return d


def _weights(d: int, off_diagonal: float, like: torch.Tensor) -> torch.Tensor:
    w = torch.ones(d * (d + 1) // 2, dtype=like.dtype, device=like.device)
    w[d:] = off_diagonal
    return w


def _vectorise(x: torch.Tensor, off_diagonal: float) -> torch.Tensor:
    if x.ndim < 2 or x.shape[-1] != x.shape[-2]:
        raise ShapeError(f"expected a (..., d, d) batch of symmetric matrices, got shape {tuple(x.shape)}")
    d = x.shape[-1]
    rows, cols = _indices(d)
    return x[..., rows, cols] * _weights(d, off_diagonal, x)


def _devectorise(v: torch.Tensor, off_diagonal: float) -> torch.Tensor:
    if v.ndim < 1:
        raise ShapeError(f"expected a (..., m) batch of vectors, got shape {tuple(v.shape)}")
    d = dim_from_size(v.shape[-1])
    rows, cols = _indices(d)
    vals = v / _weights(d, off_diagonal, v)
    out = v.new_zeros(*v.shape[:-1], d, d)
    out[..., rows, cols] = vals
    out[..., cols, rows] = vals
    return out


def mandel(x: torch.Tensor) -> torch.Tensor:
    """(..., d, d) symmetric -> (..., m) Mandel vectors (order in the module docstring)."""
    return _vectorise(x, SQRT2)


def unmandel(v: torch.Tensor) -> torch.Tensor:
    """(..., m) Mandel vectors -> (..., d, d) symmetric matrices; inverse of `mandel`."""
    return _devectorise(v, SQRT2)


def vech(x: torch.Tensor) -> torch.Tensor:
    """(..., d, d) symmetric -> (..., m) plain half-vectorisation (Mandel order, no sqrt 2)."""
    return _vectorise(x, 1.0)


def unvech(v: torch.Tensor) -> torch.Tensor:
    """Inverse of `vech`."""
    return _devectorise(v, 1.0)


def congruence_matrix(a: torch.Tensor) -> torch.Tensor:
    """(..., d, d) -> (..., m, m): the matrix T with mandel(a U a^T) == T @ mandel(U) for all symmetric U.

    Used to move covariances expressed in Mandel coordinates between tangent spaces.
    """
    d = a.shape[-1]
    m = d * (d + 1) // 2
    basis = unmandel(torch.eye(m, dtype=a.dtype, device=a.device))  # (m, d, d), orthonormal
    images = a.unsqueeze(-3) @ basis @ a.unsqueeze(-3).mT  # (..., m, d, d)
    return mandel(images).mT
