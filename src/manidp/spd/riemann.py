"""The affine-invariant Riemannian geometry of SPD matrices, batched over leading dimensions.

Every function takes float64 tensors (numpy arrays and lists are accepted and converted) of
shape (..., d, d); leading dimensions broadcast. With `validate=True` (the default) SPD inputs
are checked and a `NotSPDError` names the problem; `validate=False` is the fast path for inner
loops whose inputs are already known to be SPD.

Formulas (S the base point):
    Log_S(X) = S^1/2 logm(S^-1/2 X S^-1/2) S^1/2
    Exp_S(U) = S^1/2 expm(S^-1/2 U S^-1/2) S^1/2
    d(A, B)  = || logm(A^-1/2 B A^-1/2) ||_F
    transport A -> B:  U -> E U E^T,  E = A^1/2 (A^-1/2 B A^-1/2)^1/2 A^-1/2
    <U, V>_S = trace(S^-1 U S^-1 V)
"""

from __future__ import annotations

from typing import Any

import torch

from manidp.spd.checks import check_spd, check_symmetric
from manidp.spd.functions import (
    EIGENVALUE_FLOOR,
    LOG,
    LOG_OVER_X,
    SymmetricEig,
    expm,
    logm,
    sqrtm,
    sqrtm_and_invsqrtm,
    sym,
)
from manidp.utils.tensor import as_float64


def _spd(x: Any, name: str, validate: bool) -> torch.Tensor:
    return check_spd(x, name) if validate else as_float64(x, name)


def _tangent(u: Any, name: str, validate: bool) -> torch.Tensor:
    return check_symmetric(u, name) if validate else as_float64(u, name)


def _whiten(chol: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """L^-1 x L^-T for the Cholesky factor L of the base point.

    An explicit inverse of the (well-conditioned, triangular) factor: for batches of small
    matrices it is about 10x faster than two batched triangular solves, at the same accuracy.
    """
    inv = torch.linalg.inv(chol)
    return sym(inv @ x @ inv.mT)


def _color(chol: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """L y L^T."""
    return sym(chol @ y @ chol.mT)


def log_map(base: Any, x: Any, *, validate: bool = True) -> torch.Tensor:
    """Logarithmic map Log_base(x): (..., d, d) SPD, (..., d, d) SPD -> (..., d, d) symmetric.

    Computed as L logm(L^-1 x L^-T) L^T with base = L L^T, which equals the S^1/2 form exactly
    (L = S^1/2 Q for an orthogonal Q) and needs one eigendecomposition instead of two.
    """
    base, x = _spd(base, "base", validate), _spd(x, "x", validate)
    chol = torch.linalg.cholesky(sym(base))  # at the base's own batch shape; matmuls broadcast
    return _color(chol, logm(_whiten(chol, x)))


def exp_map(base: Any, u: Any, *, validate: bool = True) -> torch.Tensor:
    """Exponential map Exp_base(u): (..., d, d) SPD, (..., d, d) symmetric -> (..., d, d) SPD.

    Computed as L expm(L^-1 u L^-T) L^T with base = L L^T (see `log_map`).
    """
    base, u = _spd(base, "base", validate), _tangent(u, "u", validate)
    chol = torch.linalg.cholesky(sym(base))
    return _color(chol, expm(_whiten(chol, u)))


def _whitened_eig(chol_inv: torch.Tensor, b: torch.Tensor) -> tuple[SymmetricEig, torch.Tensor, torch.Tensor]:
    """The eigenvalues of C = L^-1 b L^-T (closed form for 3x3) and their clamped logs."""
    eig = SymmetricEig(sym(chol_inv @ b @ chol_inv.mT))
    lam = eig.eigenvalues.clamp_min(EIGENVALUE_FLOOR)
    return eig, lam, torch.log(lam)


def _congruence_t(chol_inv: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """L^-T g L^-1."""
    return chol_inv.mT @ g @ chol_inv


def _grad_b(chol_inv: torch.Tensor, eig: SymmetricEig, lam: torch.Tensor, log_lam: torch.Tensor, grad):
    """L^-T V diag(2 grad log(lambda) / lambda) V^T L^-1."""
    g = eig.function(LOG_OVER_X, values=log_lam / lam, scale=2.0 * grad)
    return _congruence_t(chol_inv, g)


class _DistanceSq(torch.autograd.Function):
    """d^2(a, b) = sum_i log(lambda_i)^2, lambda_i the eigenvalues of C = L^-1 b L^-T, a = L L^T.

    Closed-form backward with C = V diag(lambda) V^T:
        d d^2 / d b =  L^-T V diag(2 log(lambda) / lambda) V^T L^-1
        d d^2 / d a = -L^-T V diag(2 log(lambda)) V^T L^-1
    Both are matrix functions V f(Lambda) V^T of C, which are unique even where eigenvalues
    repeat (a == b included), so the gradient is exact everywhere; for 3x3 they are evaluated
    without eigenvectors (`SymmetricEig`).
    """

    @staticmethod
    def forward(ctx, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        chol_inv = torch.linalg.inv(torch.linalg.cholesky(sym(a)))
        eig, lam, log_lam = _whitened_eig(chol_inv, b)
        ctx.save_for_backward(chol_inv, lam, log_lam)
        ctx.eig = eig
        return log_lam.square().sum(-1)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor):  # type: ignore[override]
        chol_inv, lam, log_lam = ctx.saved_tensors
        eig = ctx.eig
        grad_a = grad_b = None
        if ctx.needs_input_grad[0]:
            grad_a = _congruence_t(chol_inv, eig.function(LOG, values=log_lam, scale=-2.0 * grad))
        if ctx.needs_input_grad[1]:
            grad_b = _grad_b(chol_inv, eig, lam, log_lam, grad)
        return grad_a, grad_b


class _DistanceSqToReference(torch.autograd.Function):
    """d^2(reference, b) for a fixed reference given by its inverse Cholesky factor; grad in b only."""

    @staticmethod
    def forward(ctx, chol_inv: torch.Tensor, b: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        eig, lam, log_lam = _whitened_eig(chol_inv, b)
        ctx.save_for_backward(chol_inv, lam, log_lam)
        ctx.eig = eig
        return log_lam.square().sum(-1)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor):  # type: ignore[override]
        chol_inv, lam, log_lam = ctx.saved_tensors
        return None, _grad_b(chol_inv, ctx.eig, lam, log_lam, grad)


class DistanceReference:
    """Fixed SPD reference matrices (..., d, d) prepared once for many `distance_sq(reference, b)`
    evaluations (e.g. the target profile over all denoising steps of one action chunk)."""

    def __init__(self, reference: Any, *, validate: bool = True) -> None:
        self.matrix = _spd(reference, "reference", validate).detach()
        self.chol_inv = torch.linalg.inv(torch.linalg.cholesky(sym(self.matrix)))

    @classmethod
    def from_factor(cls, matrix: torch.Tensor, chol_inv: torch.Tensor) -> DistanceReference:
        """A reference from matrices and their inverse Cholesky factors computed earlier (e.g. rows of a
        reference built once for many targets)."""
        ref = cls.__new__(cls)
        ref.matrix, ref.chol_inv = matrix, chol_inv
        return ref

    def __getitem__(self, index: Any) -> DistanceReference:
        """The references at `index` of the leading dimensions."""
        return DistanceReference.from_factor(self.matrix[index], self.chol_inv[index])

    def distance_sq(self, b: Any, *, validate: bool = True) -> torch.Tensor:
        """d^2(reference, b) (...,), differentiable in b."""
        b = _spd(b, "b", validate)
        chol_inv, b = torch.broadcast_tensors(self.chol_inv, b)
        return _DistanceSqToReference.apply(chol_inv, b)


def distance_sq(a: Any, b: Any, *, validate: bool = True) -> torch.Tensor:
    """Squared affine-invariant distance d^2(a, b): (..., d, d) x2 -> (...).

    Computed from the eigenvalues of L^-1 b L^-T (a = L L^T) with a closed-form backward, so
    its gradient is exact and finite everywhere, including a == b and repeated eigenvalues
    (autodiff through eigenvectors is not). Use this, not `distance`, as an objective.
    """
    a, b = _spd(a, "a", validate), _spd(b, "b", validate)
    a, b = torch.broadcast_tensors(a, b)
    return _DistanceSq.apply(a, b)


def distance(a: Any, b: Any, *, validate: bool = True) -> torch.Tensor:
    """Affine-invariant distance d(a, b) (...,). Not differentiable at a == b; see `distance_sq`."""
    return distance_sq(a, b, validate=validate).clamp_min(0.0).sqrt()


def transport_operator(a: Any, b: Any, *, validate: bool = True) -> torch.Tensor:
    """E with transport(a, b, u) = E u E^T: E = a^1/2 (a^-1/2 b a^-1/2)^1/2 a^-1/2, (..., d, d)."""
    a, b = _spd(a, "a", validate), _spd(b, "b", validate)
    a_half, a_ihalf = sqrtm_and_invsqrtm(a)
    return a_half @ sqrtm(sym(a_ihalf @ b @ a_ihalf)) @ a_ihalf


def transport(a: Any, b: Any, u: Any, *, validate: bool = True) -> torch.Tensor:
    """Parallel transport of the tangent vector u at a to the tangent space at b (...,d,d)."""
    e = transport_operator(a, b, validate=validate)
    u = _tangent(u, "u", validate)
    return sym(e @ u @ e.mT)


def inner(base: Any, u: Any, v: Any, *, validate: bool = True) -> torch.Tensor:
    """Affine-invariant inner product <u, v>_base = trace(base^-1 u base^-1 v), (...)."""
    base = _spd(base, "base", validate)
    u, v = _tangent(u, "u", validate), _tangent(v, "v", validate)
    bu = torch.linalg.solve(base, u)
    bv = torch.linalg.solve(base, v)
    return (bu * bv.mT).sum((-2, -1))


def geodesic(a: Any, b: Any, s: Any, *, validate: bool = True) -> torch.Tensor:
    """Point at fraction s of the geodesic from a (s=0) to b (s=1): Exp_a(s Log_a(b))."""
    a, b = _spd(a, "a", validate), _spd(b, "b", validate)
    s = as_float64(s, "s")[..., None, None]
    return exp_map(a, s * log_map(a, b, validate=False), validate=False)
