"""Weighted Karcher (Fréchet) mean of SPD matrices under the affine-invariant metric."""

from __future__ import annotations

from typing import Any

import torch

from manidp.errors import InvalidInputError, ShapeError
from manidp.spd.checks import check_spd
from manidp.spd.functions import expm, logm, sqrtm_and_invsqrtm, sym
from manidp.spd.riemann import exp_map, log_map
from manidp.utils.tensor import as_float64, check_finite


def mean(
    xs: Any,
    weights: Any | None = None,
    *,
    max_iter: int = 50,
    tol: float = 1e-12,
    validate: bool = True,
) -> torch.Tensor:
    """Karcher mean of (..., N, d, d) SPD matrices with optional weights (..., N) -> (..., d, d).

    Gauss-Newton iteration M <- Exp_M(sum_n w_n Log_M(X_n)) from the log-Euclidean mean,
    stopped when the Riemannian norm of the step falls below `tol` (or after `max_iter`).
    Weights must be non-negative with a positive sum; they are normalised here.
    """
    xs = check_spd(xs, "xs") if validate else as_float64(xs, "xs")
    if xs.ndim < 3:
        raise ShapeError(f"xs must be (..., N, d, d) with N matrices, got shape {tuple(xs.shape)}")
    n = xs.shape[-3]
    if weights is None:
        w = torch.full(xs.shape[:-2], 1.0 / n, dtype=xs.dtype)
    else:
        w = as_float64(weights, "weights")
        if w.shape[-1:] != (n,):
            raise ShapeError(f"weights must have shape (..., {n}) to match xs, got {tuple(w.shape)}")
        check_finite(w, "weights")
        if bool((w < 0).any()):
            raise InvalidInputError("weights must be non-negative")
        total = w.sum(-1, keepdim=True)
        if bool((total <= 0).any()):
            raise InvalidInputError("weights must have a positive sum")
        w = w / total
        w, _ = torch.broadcast_tensors(w, xs[..., 0, 0])
    wm = w[..., None, None]
    m = expm(sym((wm * logm(xs)).sum(-3)))
    for _ in range(max_iter):
        step = (wm * log_map(m.unsqueeze(-3), xs, validate=False)).sum(-3)
        m = exp_map(m, step, validate=False)
        _, m_ihalf = sqrtm_and_invsqrtm(m)
        if float((m_ihalf @ step @ m_ihalf).square().sum((-2, -1)).max()) < tol**2:
            break
    return m
