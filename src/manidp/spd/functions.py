"""Matrix functions of symmetric matrices, batched over leading dimensions (no per-matrix loops).

All functions take (..., d, d) float64 tensors and assume symmetric input (no validation here).

For 3x3 matrices (the ellipsoids of this project) `logm`, `expm`, `sqrtm`, `sqrtm_and_invsqrtm`,
`powm` and `SymmetricEig` use a closed form (see `spectrum3`) instead of a batched `eigh`, which for
3x3 matrices is dominated by per-matrix LAPACK overhead (about 10x slower). For any x = q I + S,
with P the spectral projector of its isolated eigenvalue l_iso and l_a <= l_b the other pair,

    f(x) = f(l_iso) P + (f(l_a) + f(l_b)) / 2 (I - P) + f[l_a, l_b] K,   K = (S - m I)(I - P),

m the pair's mean: exact for every symmetric x, with no eigenvectors of the pair (which are
ill-conditioned when it is nearly repeated) and f[l_a, l_b] = (f(l_b) - f(l_a)) / (l_b - l_a), or
f' at the mean below a relative gap of 1e-8. Matrices outside the range where that is accurate
(|q| + ||S|| outside 1e+-100, non-finite results, eigenvalues at or below the clamping floor of
log / powers) are recomputed with `eigh` and scattered back; so are inputs that require grad
(autodiff then goes through `eigh`, as before), other dtypes and other sizes.

Accuracy (against 40-digit references): eigenvalues to eps * ||x||, the smallest one of graded
positive definite matrices relatively (see `spectrum3`), and f(x) normwise at least as accurate as
with `eigh` for random, repeated, nearly repeated (gap 1e-9), ill-conditioned and scaled matrices.
Unlike `eigh`'s, the errors of two functions of one x are not tied to shared eigenvectors, so round
trips such as expm(logm(x)) hold to about eps * condition number rather than eps, and congruences of
ill-conditioned whitened matrices (the distance gradient) are up to a few times less accurate.

The closed form uses elementwise tensor ops only, and of the transcendental ones (which MKL runs
multi-threaded even on small tensors, costly on a busy machine) one call per matrix function:
roots come from `rsqrt` and the characteristic cubic is solved by Newton's method, not `acos/cos`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import torch

EIGENVALUE_FLOOR = 1e-15
"""Eigenvalues are clamped to this before log / inverse square roots, so near-singular input
stays finite. SPD inputs in this project (ellipsoids of real arms) are many orders above it."""

_FAST3_MIN_SCALE, _FAST3_MAX_SCALE = 1e-100, 1e100
"""The closed form squares entries: outside this range of |q| + ||S|| / sqrt(6) it uses `eigh`."""
_POSITIVE_FLOOR = 1e3 * EIGENVALUE_FLOOR
"""Log / power functions use the closed form for eigenvalues above this only (`eigh` clamps)."""
_CLOSE = 1e-8
"""Relative gap below which f[a, b] is f' at the mean (its error, O(gap^2), is then below eps)."""
_NEWTON_STEPS = 3
"""Newton steps for the isolated root of the characteristic cubic (see `spectrum3`)."""

Sym3 = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]
"""The distinct entries (00, 11, 22, 01, 02, 12) of symmetric 3x3 matrices, each (...,)."""


def sym(x: torch.Tensor) -> torch.Tensor:
    """Symmetric part (x + x^T) / 2."""
    return 0.5 * (x + x.mT)


def apply_eigen(x: torch.Tensor, fn: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
    """V diag(fn(w)) V^T for the eigendecomposition x = V diag(w) V^T (any d, via `eigh`)."""
    w, v = torch.linalg.eigh(x)
    return (v * fn(w).unsqueeze(-2)) @ v.mT


# ----------------------------------------------------------------------------------------------
# closed form for 3x3


class Spectrum3(NamedTuple):
    """Spectral data of symmetric 3x3 matrices x = q I + S, batch shape (...)."""

    lam: torch.Tensor
    """(3, ...): the eigenvalues (l_iso, l_a, l_b): the isolated one (farther from the middle one)
    and the other pair, l_a <= l_b. Not sorted: see `eigenvalues`."""
    gap: torch.Tensor
    """l_b - l_a >= 0, (...)."""
    adj: Sym3
    """adj(S - mu I), mu = l_iso - q; P = adj / trace(adj) projects onto l_iso's eigenvector."""
    inv_tr: torch.Tensor
    """1 / trace(adj), (...)."""
    rest: Sym3
    """K = (S - m I)(I - P), m the pair's (shifted) mean: zero on P, eigenvalues -+gap / 2 on its
    orthogonal complement."""
    scale: torch.Tensor
    """|q| + ||S||_F / sqrt(6), (...)."""

    @property
    def ok(self) -> torch.Tensor:
        """(...) bool: the closed form applies (input of moderate scale; non-finite results are
        caught later)."""
        return (self.scale >= _FAST3_MIN_SCALE) & (self.scale <= _FAST3_MAX_SCALE)

    @property
    def eigenvalues(self) -> torch.Tensor:
        """(..., 3), ascending."""
        iso, a, b = self.lam.unbind(0)
        top = iso >= b
        return torch.stack([torch.where(top, a, iso), torch.where(top, b, a), torch.where(top, iso, b)], -1)

    @property
    def proj(self) -> Sym3:
        """P, the spectral projector onto the eigenvector of l_iso."""
        return tuple(e * self.inv_tr for e in self.adj)  # type: ignore[return-value]


_TINY = 1e-280
"""Floor under squares before rsqrt / reciprocal (far below the squares of in-range scales)."""


def entries3(x: torch.Tensor) -> Sym3:
    """The distinct entries (00, 11, 22, 01, 02, 12) of symmetric (..., 3, 3) matrices, read from the
    lower triangle, as contiguous (...) tensors (or views)."""
    return (
        x[..., 0, 0],
        x[..., 1, 1],
        x[..., 2, 2],
        x[..., 1, 0].contiguous(),
        x[..., 2, 0].contiguous(),
        x[..., 2, 1].contiguous(),
    )


def spectrum3(x: torch.Tensor) -> Spectrum3:
    """Closed-form spectral data of symmetric (..., 3, 3) float64 matrices (lower triangle read);
    see `spectrum3_entries`."""
    return spectrum3_entries(entries3(x))


def spectrum3_entries(x: Sym3, refine: bool = True) -> Spectrum3:
    """Closed-form spectral data of symmetric 3x3 float64 matrices given by their entries `x`.

    1. q = trace / 3, S = x - q I, p = ||S||_F / sqrt(6): the eigenvalues of S are p t, t the roots
       of t^3 - 3 t = 2 r, r = det(S / p) / 2 in [-1, 1]. The isolated root is the largest if r >= 0
       (else the smallest, by t -> -t), in [sqrt(3), 2] for |r|; it is concave in |r|, so the
       smaller of its tangents at |r| = 0 and 1 bounds it from above (by 0.014 at most) and Newton's
       method converges monotonically from there (3 steps: errors 2e-4, 2e-8, 2e-16), with
       derivative 3 t^2 - 3 >= 6: mu = +-p t is accurate to rounding.
       (Only the isolated root is used: the trigonometric split of a nearly repeated pair is good
       to about sqrt(eps) only.)
    2. P = adj(S - mu I) / trace(adj(S - mu I)): the adjugate of a symmetric rank-2 matrix is
       (product of its nonzero eigenvalues) v v^T, and the trace is >= spread^2 / 2 (mu is
       isolated), so P is well conditioned.
    3. K = S + (mu / 2) I - (3 mu / 2) P = (S - m I)(I - P), m = -mu / 2, has eigenvalues 0, -+gap / 2,
       so gap = sqrt(2) ||K||_F, a sum of squares without cancellation, and the pair is
       q + m -+ gap / 2. All eigenvalues are accurate to eps * ||x|| (as `eigh`'s), nearly repeated
       ones included.
    4. With `refine`: for positive definite x, the smallest eigenvalue is det(x) / (product of the
       others) where that is clearly more accurate (relatively), as for graded matrices. (Functions
       such as exp that need eigenvalues to eps * ||x|| only can skip it.)
    """
    lam_iso, lam_a, gap, adj, inv_tr, rest, scale, mu, squares = _spectrum3_steps123(x)
    if not refine:
        return Spectrum3(torch.stack([lam_iso, lam_a, lam_a + gap], 0), gap, adj, inv_tr, rest, scale)

    # 4. l_min = det(x) / (product of the others) where the cofactor sum's relative error bound
    # eps * T / det (T the sum of its terms' moduli) is well below eps * scale / l_min, the above's
    # (graded matrices, e.g. whitened ones: eigh is relatively accurate there too). A pair keeps its gap.
    a00, a11, a22, a01, a02, a12 = x
    q01, q02, q12 = squares
    top = (mu >= 0.0).to(mu.dtype)
    low = torch.lerp(lam_iso, lam_a, top)
    others = torch.lerp(lam_a, lam_iso, top) * (lam_a + gap)
    d012 = a00 * a11 * a22
    u = a00 * q12
    u.addcmul_(a11, q02).addcmul_(a22, q01)
    w = a01 * a02 * a12
    det = (d012 - u).add_(w, alpha=2.0)
    bound = (d012 + u).add_(w.abs(), alpha=2.0)
    refine_mask = (low > 0.0) & (det > 0.0) & ((bound / det) * (low / scale) < 0.25)  # clearly better
    delta = torch.where(refine_mask, det / others - low, 0.0)
    lam = torch.stack([lam_iso + (1.0 - top) * delta, (lam_a + top * delta), lam_a + gap + top * delta], 0)
    return Spectrum3(lam, gap, adj, inv_tr, rest, scale)


def _spectrum3_steps123(x: Sym3):
    """Steps 1-3 of `spectrum3_entries`: (l_iso, l_a, gap, adj, 1 / trace(adj), K, scale, mu, the
    squares of the off-diagonal entries). In-place ops on fresh temporaries and early `del`s keep
    the working set small (for batches of 10^4 matrices, a fresh tensor per op is slower than the
    arithmetic)."""
    a00, a11, a22, a01, a02, a12 = x
    q = (a00 + a11).add_(a22).mul_(1.0 / 3.0)
    s00, s11, s22 = a00 - q, a11 - q, a22 - q
    q01, q02, q12 = a01 * a01, a02 * a02, a12 * a12
    p2 = s00 * s00
    p2.addcmul_(s11, s11).addcmul_(s22, s22).add_((q01 + q02).add_(q12), alpha=2.0).mul_(1.0 / 6.0)
    inv_p = torch.rsqrt(p2.clamp_min(_TINY))  # S / p stays bounded even for S ~ 0
    p = p2.mul_(inv_p)
    scale = q.abs().add_(p)

    b00, b11, b22 = s00 * inv_p, s11 * inv_p, s22 * inv_p
    b01, b02, b12 = a01 * inv_p, a02 * inv_p, a12 * inv_p
    del inv_p
    det_b = b00 * (b11 * b22).addcmul_(b12, b12, value=-1.0)
    det_b.addcmul_(b01, (b01 * b22).addcmul_(b12, b02, value=-1.0), value=-1.0)
    det_b.addcmul_(b02, (b01 * b12).addcmul_(b11, b02, value=-1.0))
    del b00, b11, b22, b01, b02, b12
    two_rho = det_b.abs().clamp_max_(2.0)  # 2 |r|
    # tangents sqrt(3) + |r| / 3 and 2 - 2 (1 - |r|) / 9; Newton step t <- (2 t^3 + 2|r|) / (3 t^2 - 3)
    t = torch.minimum((two_rho * (1.0 / 6.0)).add_(math.sqrt(3.0)), (two_rho * (1.0 / 9.0)).add_(16.0 / 9.0))
    two_rho_3 = two_rho.mul_(1.0 / 3.0)
    for _ in range(_NEWTON_STEPS):
        t2 = t * t
        t = torch.addcmul(two_rho_3, t2, t, value=2.0 / 3.0).div_(t2.sub_(1.0))
    del t2, two_rho_3
    mu = t.mul_(p).copysign_(det_b)
    del det_b, p

    m00, m11, m22 = s00 - mu, s11 - mu, s22 - mu
    adj = (
        (m11 * m22).sub_(q12),
        (m00 * m22).sub_(q02),
        (m00 * m11).sub_(q01),
        (a02 * a12).addcmul_(a01, m22, value=-1.0),
        (a01 * a12).addcmul_(a02, m11, value=-1.0),
        (a01 * a02).addcmul_(m00, a12, value=-1.0),
    )
    del m00, m11, m22
    inv_tr = (adj[0] + adj[1]).add_(adj[2]).clamp_min_(_TINY).reciprocal_()
    half = mu * 0.5
    c = (mu * 1.5).mul_(inv_tr)
    rest = (
        s00.add_(half).addcmul_(c, adj[0], value=-1.0),
        s11.add_(half).addcmul_(c, adj[1], value=-1.0),
        s22.add_(half).addcmul_(c, adj[2], value=-1.0),
        torch.addcmul(a01, c, adj[3], value=-1.0),
        torch.addcmul(a02, c, adj[4], value=-1.0),
        torch.addcmul(a12, c, adj[5], value=-1.0),
    )
    del c, s00, s11, s22
    gap2 = rest[0] * rest[0]
    gap2.addcmul_(rest[1], rest[1]).addcmul_(rest[2], rest[2])
    off2 = rest[3] * rest[3]
    off2.addcmul_(rest[4], rest[4]).addcmul_(rest[5], rest[5])
    gap2.add_(off2, alpha=2.0).mul_(2.0)
    del off2
    gap = torch.rsqrt(gap2.clamp_min(_TINY)).mul_(gap2)
    del gap2
    lam_iso, lam_a = q + mu, (q - half).sub_(gap * 0.5)
    return lam_iso, lam_a, gap, adj, inv_tr, rest, scale, mu, (q01, q02, q12)


class _Fn(NamedTuple):
    """A scalar function for the closed form and for `eigh`."""

    values: Callable[[torch.Tensor], torch.Tensor]
    """f of the eigenvalues (3, ...) (one call, so one transcendental op)."""
    dd: Callable[[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
    """f[a, b] from (a, b, h = b - a >= 0, f(a), f(b)), accurate for small and zero h."""
    positive: bool
    """Defined for positive eigenvalues only: eigenvalues at or below `_POSITIVE_FLOOR` go to
    `eigh`, which clamps them to `EIGENVALUE_FLOOR`."""
    eigen: Callable[[torch.Tensor], torch.Tensor]
    """The function for `eigh`'s eigenvalues (with the clamping)."""


def _quotient(h: torch.Tensor, fa: torch.Tensor, fb: torch.Tensor, far: torch.Tensor, near: torch.Tensor):
    """(f(b) - f(a)) / h where `far`, else `near` (f' at the mean). Where h is small the quotient's
    relative error (eps |f| / (h |f'|)) multiplies K, of norm h / sqrt(2): harmless."""
    return torch.where(far, (fb - fa) / h.clamp_min(_TINY), near)


def _dd_exp(a, b, h, fa, fb):
    return _quotient(h, fa, fb, h > _CLOSE, 0.5 * (fa + fb))  # f' = f; error exp(m) h^2 / 12


def _dd_log(a, b, h, fa, fb):
    return _quotient(h, fa, fb, h > _CLOSE * a, 2.0 / (a + b))


def _dd_log_over_x(a, b, h, fa, fb):
    # g = log(x) / x, g' = (1 - log x) / x^2; log(a) = a g(a)
    return _quotient(h, fa, fb, h > _CLOSE * a, (1.0 - 0.5 * (a * fa + b * fb)) / (a * b))


def _dd_sqrt(a, b, h, fa, fb):
    return 1.0 / (fa + fb)  # exact


def _dd_invsqrt(a, b, h, fa, fb):
    fab = fa * fb
    return -(fab * fab) / (fa + fb)  # exact: (1/sqrt(b) - 1/sqrt(a)) / (b - a)


def _power_fn(p: float) -> _Fn:
    if p == 0.5:
        return _SQRT
    if p == -0.5:
        return _INVSQRT

    def dd(a, b, h, fa, fb):
        return _quotient(h, fa, fb, h > _CLOSE * a, p * (fa + fb) / (a + b))  # f' = p f / x

    return _Fn(lambda w: w**p, dd, True, lambda w: w.clamp_min(EIGENVALUE_FLOOR) ** p)


_EXP = _Fn(torch.exp, _dd_exp, False, torch.exp)
_LOG = _Fn(torch.log, _dd_log, True, lambda w: torch.log(w.clamp_min(EIGENVALUE_FLOOR)))
_SQRT = _Fn(lambda w: w * torch.rsqrt(w), _dd_sqrt, True, lambda w: torch.sqrt(w.clamp_min(EIGENVALUE_FLOOR)))
_INVSQRT = _Fn(torch.rsqrt, _dd_invsqrt, True, lambda w: torch.rsqrt(w.clamp_min(EIGENVALUE_FLOOR)))
LOG_OVER_X = _Fn(
    lambda w: torch.log(w) / w,
    _dd_log_over_x,
    True,
    lambda w: torch.log(w.clamp_min(EIGENVALUE_FLOOR)) / w.clamp_min(EIGENVALUE_FLOOR),
)
"""log(x) / x (the gradient of the squared distance)."""
LOG = _LOG
"""log(x)."""


def _combine3(
    adj: Sym3, inv_tr: torch.Tensor, rest: Sym3, cp: torch.Tensor, ci: torch.Tensor, ck: torch.Tensor
):
    """The entries of cp P + ci I + ck K (P = adj * inv_tr, K = rest: see `Spectrum3`)."""
    cpt = cp * inv_tr
    e = [(ck * rest[i]).addcmul_(cpt, adj[i]) for i in range(6)]
    return (e[0].add_(ci), e[1].add_(ci), e[2].add_(ci), e[3], e[4], e[5])


def matrix3(e: Sym3) -> torch.Tensor:
    """Symmetric (..., 3, 3) matrices from their entries (00, 11, 22, 01, 02, 12), contiguous.

    (Stacked along a new first dimension and copied once into the transposed layout: stacking along a
    last dimension, or a `contiguous` of the transpose, is several times slower.)"""
    d0, d1, d2, e01, e02, e12 = e
    rows = torch.stack(torch.broadcast_tensors(d0, e01, e02, e01, d1, e12, e02, e12, d2), 0)
    out = torch.empty((*rows.shape[1:], 3, 3), dtype=rows.dtype, device=rows.device)
    out.view(*rows.shape[1:], 9).movedim(-1, 0).copy_(rows)
    return out


def _assemble3(sp: Spectrum3, cp: torch.Tensor, ci: torch.Tensor, ck: torch.Tensor) -> torch.Tensor:
    """cp P + ci I + ck K as (..., 3, 3)."""
    return matrix3(_combine3(sp.adj, sp.inv_tr, sp.rest, cp, ci, ck))


def expm3_entries(x: Sym3) -> tuple[Sym3, torch.Tensor]:
    """exp of symmetric 3x3 float64 matrices given by their entries (00, 11, 22, 01, 02, 12): the
    entries of exp(x) by the closed form of `expm`, and the scale of x (...).

    No fallback here: the caller must recompute (e.g. with `expm`) the matrices whose scale is above
    `_FAST3_MAX_SCALE` or whose result is not finite. Below `_FAST3_MIN_SCALE` the result is exact
    to rounding (exp(x) = I + x there and the closed form's absolute errors are O(scale))."""
    lam_iso, lam_a, gap, adj, inv_tr, rest, scale, _, _ = _spectrum3_steps123(x)
    f_iso, fa, fb = torch.exp(lam_iso), torch.exp(lam_a), torch.exp(lam_a + gap)  # 3 calls: no stacking
    ci = (fa + fb).mul_(0.5)
    ck = _quotient(gap, fa, fb, gap > _CLOSE, ci)  # as _dd_exp: f' at the mean is ci
    # cp P + ci I + ck K (`_combine3`), in place on K
    cpt = f_iso.sub_(ci).mul_(inv_tr)
    e = [rest[i].mul_(ck).addcmul_(cpt, adj[i]) for i in range(6)]
    return (e[0].add_(ci), e[1].add_(ci), e[2].add_(ci), e[3], e[4], e[5]), scale


FAST3_MIN_BATCH = 256
"""The closed form runs about 25 elementwise passes: below this many 3x3 matrices one LAPACK `eigh`
call is faster (measured crossover 256-300 on this project's CPU machine)."""


def _fast3(x: torch.Tensor) -> bool:
    return (
        x.ndim >= 2
        and x.shape[-1] == 3
        and x.shape[-2] == 3
        and x.dtype == torch.float64
        and x.numel() >= 9 * FAST3_MIN_BATCH
        and not (x.requires_grad and torch.is_grad_enabled())
    )


class SymmetricEig:
    """The eigenvalues of symmetric (..., d, d) matrices and matrix functions of them,
    V diag(f(w)) V^T, for several f from one decomposition.

    3x3 float64 matrices use the closed form (`spectrum3`), with `eigh` for the matrices it does not
    cover; other shapes / dtypes and inputs that require grad use `eigh` (differentiable).
    """

    def __init__(self, x: torch.Tensor) -> None:
        self.x = x
        self._sp: Spectrum3 | None = None
        if _fast3(x):
            self._sp = spectrum3(x)
            self._fallback = ~self._sp.ok
            self._lam = self._sp.lam.movedim(0, -1)
            self._eigh: tuple[torch.Tensor, torch.Tensor] | None = None
            if bool(self._fallback.any()):
                w, v = torch.linalg.eigh(x[self._fallback])
                self._lam = self._lam.clone()
                self._lam[self._fallback] = w
                self._eigh = (w, v)
        else:
            self._lam, self._v = torch.linalg.eigh(x)

    @property
    def eigenvalues(self) -> torch.Tensor:
        """(..., d). In ascending order only on the `eigh` path; in the closed form the order is
        (isolated, pair low, pair high): use them for order-free quantities."""
        return self._lam

    def function(
        self, fn: _Fn, values: torch.Tensor | None = None, scale: torch.Tensor | None = None
    ) -> torch.Tensor:
        """scale * fn(x), (..., d, d).

        `values`: fn of `eigenvalues` (with fn's clamping), when already at hand; `scale` (...).
        """
        if self._sp is None:
            w = self._lam
            f = fn.eigen(w) if values is None else values
            if scale is not None:
                f = f * scale[..., None]
            return (self._v * f.unsqueeze(-2)) @ self._v.mT
        sp = self._sp
        f_iso, fa, fb = (fn.values(sp.lam) if values is None else values.movedim(-1, 0)).unbind(0)
        _, lam_a, lam_b = sp.lam.unbind(0)
        ck = fn.dd(lam_a, lam_b, sp.gap, fa, fb)
        ci = 0.5 * (fa + fb)
        cp = f_iso - ci
        if scale is not None:
            cp, ci, ck = cp * scale, ci * scale, ck * scale
        bad = self._fallback | ~torch.isfinite(cp + ci + ck)
        if fn.positive:
            bad = bad | (torch.minimum(sp.lam[0], lam_a) <= _POSITIVE_FLOOR)
        out = _assemble3(sp, cp, ci, ck)
        if bool(bad.any()):
            if bool((bad & ~self._fallback).any()) or self._eigh is None:
                w, v = torch.linalg.eigh(self.x[bad])
            else:
                w, v = self._eigh
            f = fn.eigen(w)
            if scale is not None:
                f = f * scale[bad][..., None]
            out[bad] = (v * f.unsqueeze(-2)) @ v.mT
        return out


def logm(x: torch.Tensor) -> torch.Tensor:
    """Matrix logarithm of SPD matrices."""
    return SymmetricEig(x).function(_LOG)


def expm(x: torch.Tensor) -> torch.Tensor:
    """Matrix exponential of symmetric matrices."""
    return SymmetricEig(x).function(_EXP)


def sqrtm(x: torch.Tensor) -> torch.Tensor:
    """Principal square root of SPD matrices."""
    return SymmetricEig(x).function(_SQRT)


def sqrtm_and_invsqrtm(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(x^1/2, x^-1/2) from a single eigendecomposition."""
    eig = SymmetricEig(x)
    if eig._sp is None:
        return eig.function(_SQRT), eig.function(_INVSQRT)
    r = torch.rsqrt(eig._sp.lam).movedim(0, -1)  # one transcendental op for both
    return eig.function(_SQRT, values=eig._sp.lam.movedim(0, -1) * r), eig.function(_INVSQRT, values=r)


def powm(x: torch.Tensor, p: float) -> torch.Tensor:
    """x^p of SPD matrices."""
    return SymmetricEig(x).function(_power_fn(float(p)))


def nearest_spd(x: torch.Tensor, rel_floor: float = 1e-6) -> torch.Tensor:
    """Project symmetric matrices onto the SPD cone: eigenvalues clipped below at
    `rel_floor * max(|largest eigenvalue|, tiny)`. SPD matrices whose eigenvalues are all above
    the floor come back unchanged (up to rounding)."""
    w, v = torch.linalg.eigh(sym(x))
    floor = rel_floor * w.abs().amax(-1, keepdim=True).clamp_min(EIGENVALUE_FLOOR)
    return (v * torch.maximum(w, floor).unsqueeze(-2)) @ v.mT
