"""The affine-invariant Riemannian geometry of SPD matrices, batched over leading dimensions.

Every function takes float64 tensors (numpy arrays and lists are accepted and converted) of
shape (..., d, d); leading dimensions broadcast. With `validate=True` (the default) SPD inputs
are checked and a `NotSPDError` names the problem; `validate=False` is the fast path for inner
loops whose inputs are already known to be SPD. `exp_map` of 3x3 inputs (that do not require grad)
runs entrywise in closed form, validation included (`_exp_map3`), several times faster.

Formulas (S the base point):
    Log_S(X) = S^1/2 logm(S^-1/2 X S^-1/2) S^1/2
    Exp_S(U) = S^1/2 expm(S^-1/2 U S^-1/2) S^1/2
    d(A, B)  = || logm(A^-1/2 B A^-1/2) ||_F
    transport A -> B:  U -> E U E^T,  E = A^1/2 (A^-1/2 B A^-1/2)^1/2 A^-1/2
    <U, V>_S = trace(S^-1 U S^-1 V)
"""

from __future__ import annotations

import math
from typing import Any

import torch

from manidp.spd.checks import SYMMETRY_RTOL, check_spd, check_symmetric
from manidp.spd.functions import (
    _FAST3_MAX_SCALE,
    EIGENVALUE_FLOOR,
    LOG,
    LOG_OVER_X,
    Sym3,
    SymmetricEig,
    expm,
    expm3_entries,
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

    Computed as L expm(L^-1 u L^-T) L^T with base = L L^T (see `log_map`). For 3x3 inputs that do
    not require grad, entrywise in closed form (`_exp_map3`), with the same validation.
    """
    base, u = as_float64(base, "base"), as_float64(u, "u")
    if _USE_FUSED3 and _fusable3(base, u):
        out = _exp_map3(base, u)
        if out is not None:
            return out
    base, u = _spd(base, "base", validate), _tangent(u, "u", validate)
    return _exp_map_general(base, u)


def _exp_map_general(base: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """exp_map of validated inputs of any size: batched Cholesky, matmuls and `expm`."""
    chol = torch.linalg.cholesky(sym(base))
    return _color(chol, expm(_whiten(chol, u)))


# ----------------------------------------------------------------------------------------------
# fused 3x3 path: Cholesky, whitening, closed-form expm and colouring on the six distinct entries

_USE_FUSED3 = True
"""Private switch (tests compare the fused 3x3 path with the general one)."""
_PIVOT_RTOL = 2.0**-40
"""The fused Cholesky takes a base as positive definite where its pivots exceed this times their
diagonal entries (about 1e-12: a margin of thousands of rounding errors over LAPACK's verdict).
Batches with a smaller or non-positive pivot (condition numbers beyond about 1e12 included) take
the general path, which validates them (or fails) exactly as before."""
_LOWER = ((0, 0), (1, 1), (2, 2), (1, 0), (2, 0), (2, 1))
"""The entries of a symmetric 3x3 matrix in the order of `Sym3` (lower triangle)."""


def _selection(rows: list[dict[int, float]]) -> torch.Tensor:
    """(len(rows), 9) matrix with the given {row-major position: coefficient} in each row."""
    sel = torch.zeros(len(rows), 9, dtype=torch.float64)
    for k, row in enumerate(rows):
        for pos, coef in row.items():
            sel[k, pos] = coef
    return sel


_GATHER3 = _selection(
    [{3 * i + j: 1.0} for i, j in _LOWER]
    + [{3 * j + i: 1.0, 3 * i + j: -1.0} for i, j in _LOWER[3:]]
    + [dict.fromkeys(range(9), 1.0)]
)
"""x.view(-1, 9) -> (10, n) rows: the `Sym3` entries 00, 11, 22, 10, 20, 21 of x, then x01 - x10,
x02 - x20, x12 - x21, and the sum of the entries (finite unless one is not, or it overflows), as
`_GATHER3 @ x.view(-1, 9).mT`. For finite x the product with this 0 / +-1 matrix is exact but for
the sum (one entry, or one correctly rounded difference, plus zeros per output), and it is one
pass of BLAS over the input, faster than indexing into the interleaved entries."""
_SCATTER3 = _selection([{3 * i + j: 1.0, 3 * j + i: 1.0} for i, j in _LOWER])
"""(6, n) `Sym3` entries -> (n, 9) row-major symmetric matrices, as `rows.mT @ _SCATTER3` (exact for
finite entries, as `_GATHER3`)."""


FUSED3_MIN_BATCH = 128
"""Below this many 3x3 pairs the general path (a few LAPACK calls) is faster than the fused one."""


def _fusable3(*xs: torch.Tensor) -> bool:
    return all(
        x.ndim >= 2
        and x.shape[-2:] == (3, 3)
        and x.dtype == torch.float64
        and x.device.type == "cpu"
        and x.numel() >= max(1, 9 * FUSED3_MIN_BATCH)
        and not (x.requires_grad and torch.is_grad_enabled())
        for x in xs
    )


def _entries3(x: torch.Tensor) -> Sym3 | None:
    """The `Sym3` entries (...) of sym(x) for (..., 3, 3) x, or None where some entry is not finite
    (or so large that their sum overflows) or some matrix is not symmetric within the tolerance of
    `check_symmetric` (the general path then reports or handles them)."""
    rows = (_GATHER3 @ x.reshape(-1, 9).mT).view(10, *x.shape[:-2])
    diff = rows[6:9]
    if not math.isfinite(float(rows[9].sum())):
        return None
    asym = float(diff.abs().amax())
    if asym > 0.0:
        if asym > SYMMETRY_RTOL:  # a bound on the relative asymmetry (scale >= 1): per matrix then
            scale = x.abs().amax(dim=(-2, -1)).clamp_min(1.0)
            if not bool((diff.abs().amax(0) <= SYMMETRY_RTOL * scale).all()):
                return None
        rows = torch.cat([rows[:3], torch.add(rows[3:6], diff, alpha=0.5)], 0)  # (x + x^T) / 2
    return tuple(rows[:6].unbind(0))  # type: ignore[return-value]


def _exp_map3(base: torch.Tensor, u: torch.Tensor) -> torch.Tensor | None:
    """exp_map for (..., 3, 3) float64 inputs, entrywise in closed form; None where some input is
    not valid, for the general path to report (or, with validate=False, handle) as before.

    The checks, on the data computed anyway: finite entries, symmetry within the tolerance of
    `check_symmetric` (`_entries3`), and positive definiteness by the pivots of the Cholesky
    factorization below (with the margin `_PIVOT_RTOL`). Valid inputs whose whitened tangent is
    outside the closed form's range or whose result is not finite (overflow) are recomputed with
    the general path, matrix by matrix.

    With base = L L^T and M = L^-1 (both lower triangular, in closed form): C = M u M^T and
    exp_map = L expm(C) L^T (`expm3_entries`), each a few dozen elementwise ops on (...) tensors;
    for 10^4 matrices about 5x faster than the general path (batched LAPACK and matmuls of 3x3
    matrices, and its separate validation, are dominated by per-matrix overhead).
    """
    b = _entries3(base)
    v = _entries3(u) if b is not None else None
    if b is None or v is None:
        return None
    b00, b11, b22, b10, b20, b21 = b
    u00, u11, u22, u10, u20, u21 = v

    # Cholesky base = L L^T (the operations of LAPACK's unblocked factorization), r_k = 1 / l_kk.
    # (In-place ops on fresh temporaries and early `del`s keep the working set small: for batches of
    # 10^4 matrices a fresh tensor per op costs more than the arithmetic.)
    l00 = torch.sqrt(b00)
    r0 = torch.reciprocal(l00)
    l10, l20 = b10 * r0, b20 * r0
    d1 = torch.addcmul(b11, l10, l10, value=-1.0)
    l11 = torch.sqrt(d1)
    r1 = torch.reciprocal(l11)
    l21 = torch.addcmul(b21, l20, l10, value=-1.0).mul_(r1)
    d2 = torch.addcmul(b22, l20, l20, value=-1.0).addcmul_(l21, l21, value=-1.0)
    l22 = torch.sqrt(d2)
    r2 = torch.reciprocal(l22)
    # margins of the pivots, d_k - _PIVOT_RTOL b_kk, and min(b00, d1): NaN (non-positive pivots)
    # propagates through the minimum and the reductions below
    d1.add_(b11, alpha=-_PIVOT_RTOL)
    torch.minimum(d1, b00, out=d1)
    d2.add_(b22, alpha=-_PIVOT_RTOL)

    # M = L^-1: m_kk = r_k, m10 = -n10, m21 = -n21 with n10 = l10 r0 r1, n21 = l21 r1 r2,
    # m20 = -(m21 l10 + r2 l20) r0 = (n21 l10 - r2 l20) r0
    n10 = (l10 * r0).mul_(r1)
    n21 = (l21 * r1).mul_(r2)
    m20 = (n21 * l10).addcmul_(r2, l20, value=-1.0).mul_(r0)

    # C = M u M^T (lower triangle) from T = M u
    t10 = (r1 * u10).addcmul_(n10, u00, value=-1.0)
    t11 = (r1 * u11).addcmul_(n10, u10, value=-1.0)
    t20 = (m20 * u00).addcmul_(n21, u10, value=-1.0).addcmul_(r2, u20)
    t21 = (m20 * u10).addcmul_(n21, u11, value=-1.0).addcmul_(r2, u21)
    t22 = (m20 * u20).addcmul_(n21, u21, value=-1.0).addcmul_(r2, u22)
    c00 = u00 * (r0 * r0)
    c22 = t22.mul_(r2).addcmul_(t20, m20).addcmul_(t21, n21, value=-1.0)
    c21 = t21.mul_(r1).addcmul_(t20, n10, value=-1.0)
    c20 = t20.mul_(r0)
    c11 = t11.mul_(r1).addcmul_(t10, n10, value=-1.0)
    c10 = t10.mul_(r0)
    del b, v, b00, b11, b22, b10, b20, b21, u00, u11, u22, u10, u20, u21
    del n10, n21, m20, r0, r1, r2, t10, t11, t20, t21, t22

    (x00, x11, x22, x10, x20, x21), scale = expm3_entries((c00, c11, c22, c10, c20, c21))
    del c00, c11, c22, c10, c20, c21

    # L X L^T (lower triangle) from T = L X
    t10 = (l10 * x00).addcmul_(l11, x10)
    t11 = (l10 * x10).addcmul_(l11, x11)
    t20 = (l20 * x00).addcmul_(l21, x10).addcmul_(l22, x20)
    t21 = (l20 * x10).addcmul_(l21, x11).addcmul_(l22, x21)
    t22 = (l20 * x20).addcmul_(l21, x21).addcmul_(l22, x22)
    batch = t22.shape
    e = torch.empty((6, *batch), dtype=t22.dtype)  # the Sym3 entries of the result
    torch.mul(x00, l00, out=e[0]).mul_(l00)
    torch.mul(t11, l11, out=e[1]).addcmul_(t10, l10)
    torch.mul(t22, l22, out=e[2]).addcmul_(t20, l20).addcmul_(t21, l21)
    torch.mul(t10, l00, out=e[3])
    torch.mul(t20, l00, out=e[4])
    torch.mul(t21, l11, out=e[5]).addcmul_(t20, l10)
    del x00, x11, x22, x10, x20, x21, t10, t11, t20, t21, t22

    # (a non-finite off-diagonal entry of L X L^T makes a diagonal one inf or NaN: only these are summed)
    d1_min, d2_min, scale_max, e_sum = torch.stack([d1.amin(), d2.amin(), scale.amax(), e[:3].sum()]).tolist()
    out = (e.view(6, -1).mT @ _SCATTER3).view(*batch, 3, 3)
    if d1_min > 0.0 and d2_min > 0.0 and scale_max <= _FAST3_MAX_SCALE and math.isfinite(e_sum):
        return out
    if not (d1_min > 0.0 and d2_min > 0.0):
        return None  # not clearly positive definite: the general path validates (or fails) as before
    # valid inputs, but some whitened tangents are outside the closed form's range or overflow
    redo = (scale > _FAST3_MAX_SCALE) | ~torch.isfinite(e).all(0)
    if bool(redo.any()):  # (not where only the sum of the entries overflowed)
        shape = (*batch, 3, 3)
        out[redo] = _exp_map_general(base.expand(shape)[redo], u.expand(shape)[redo])
    return out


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
