"""The fused 3x3 path of `spd.exp_map` (closed-form Cholesky, whitening, expm and colouring on the
entries) against the general path (batched Cholesky, matmuls and `expm`) and against a 4x4 embedding
(which goes through `eigh`)."""

import contextlib

import pytest
import torch

from manidp import spd
from manidp.errors import NotSPDError, ShapeError
from manidp.spd import riemann
from tests.conftest import random_spd, random_symmetric

F64 = torch.float64


@pytest.fixture(autouse=True)
def fused_for_any_batch(monkeypatch):
    """Production uses the fused path from FUSED3_MIN_BATCH pairs on; these tests check it on small ones."""
    monkeypatch.setattr(riemann, "FUSED3_MIN_BATCH", 0)


@contextlib.contextmanager
def _general_path():
    old = riemann._USE_FUSED3
    riemann._USE_FUSED3 = False
    try:
        yield
    finally:
        riemann._USE_FUSED3 = old


def _general(base, u, **kwargs):
    """exp_map by the general path, with its validation."""
    with _general_path():
        return spd.exp_map(base, u, **kwargs)


def _general_values(base, u):
    """The general path's values (also where `fused_only` replaced `_exp_map_general`)."""
    chol = torch.linalg.cholesky(riemann.sym(base))
    return riemann._color(chol, riemann.expm(riemann._whiten(chol, u)))


def _embedded(base, u):
    """exp_map of blockdiag(base, 1) and blockdiag(u, 0) (4x4: the general path with `eigh`), cut back
    to 3x3: blockdiag(exp_map(base, u), 1)."""
    base, u = torch.broadcast_tensors(torch.as_tensor(base), torch.as_tensor(u))
    b4 = torch.zeros(*base.shape[:-2], 4, 4, dtype=F64)
    u4 = torch.zeros_like(b4)
    b4[..., :3, :3], b4[..., 3, 3], u4[..., :3, :3] = base, 1.0, u
    return _general_values(b4, u4)[..., :3, :3]


@pytest.fixture
def fused_only(monkeypatch):
    """Fail if the general path is used for any matrix."""

    def fail(*args):
        raise AssertionError("the general path was used")

    monkeypatch.setattr(riemann, "_exp_map_general", fail)


def _relerrs(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """max |x - ref| / max |ref| of each matrix."""
    return (x - ref).flatten(-2).abs().amax(-1) / ref.flatten(-2).abs().amax(-1)


def _relerr(x: torch.Tensor, ref: torch.Tensor) -> float:
    """The largest of `_relerrs`."""
    return float(_relerrs(x, ref).max())


def _with_eigenvalues(eigs, n: int = 30, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    q = torch.linalg.qr(torch.randn(n, 3, 3, generator=gen, dtype=F64))[0]
    x = (q * torch.as_tensor(eigs, dtype=F64)) @ q.mT
    return 0.5 * (x + x.mT)


def _unit_tangents(base: torch.Tensor, seed: int, scale: float = 1.0) -> torch.Tensor:
    """L V L^T, base = L L^T, V random symmetric: tangents of norm ~ scale in the metric at base."""
    chol = torch.linalg.cholesky(base)
    u = chol @ random_symmetric(base.shape[0], seed=seed, scale=scale) @ chol.mT
    return 0.5 * (u + u.mT)


def _error(fn):
    try:
        fn()
    except Exception as err:
        return type(err), str(err)
    return None


# ----------------------------------------------------------------------------------------------
# accuracy


@pytest.mark.parametrize("spread", [0.5, 1.5])
def test_random_inputs_match_the_general_and_eigh_paths(spread, fused_only):
    """To rounding amplified by the conditioning of the base (condition numbers up to ~1e4 here):
    the paths differ by about eps * cond, as do the general path and the eigh path."""
    base = random_spd(1000, seed=1, spread=spread)
    u = random_symmetric(1000, seed=2)
    out = spd.exp_map(base, u)
    assert out.shape == (1000, 3, 3) and out.dtype == F64 and out.is_contiguous()
    assert torch.equal(out, out.mT)
    tol = 1e-14 * torch.linalg.cond(base)
    assert bool((_relerrs(out, _general_values(base, u)) < tol).all())
    assert bool((_relerrs(out, _embedded(base, u)) < tol).all())


def test_log_exp_identities_hold(fused_only):
    s, x = random_spd(500, seed=3, spread=1.0), random_spd(500, seed=4, spread=1.0)
    assert torch.allclose(spd.exp_map(s, spd.log_map(s, x)), x, atol=1e-10, rtol=0)
    # tangents of size 0.5 in the metric (a fixed Frobenius norm can make the whitened tangent ~30 at
    # bases with small eigenvalues, and exp_map(s, u) then too ill-conditioned for log_map to 1e-10)
    u = _unit_tangents(s, seed=5, scale=0.5)
    assert torch.allclose(spd.log_map(s, spd.exp_map(s, u)), u, atol=1e-10, rtol=0)
    assert torch.allclose(spd.exp_map(s, torch.zeros_like(s)), s, atol=1e-13, rtol=0)


@pytest.mark.parametrize("cond", [1e4, 1e8, 1e11])
def test_ill_conditioned_bases_match_the_general_path(cond, fused_only):
    """Both paths whiten with the same (ill-conditioned) factor: they agree to about eps * cond."""
    base = _with_eigenvalues([1.0 / cond, 1.0, 2.0], seed=6)
    u = _unit_tangents(base, seed=7)
    assert _relerr(spd.exp_map(base, u), _general_values(base, u)) < 1e-15 * cond
    x = random_spd(30, seed=8)
    u = spd.log_map(base, x)
    out = spd.exp_map(base, u)
    assert _relerr(out, _general_values(base, u)) < 1e-14 * cond
    assert _relerr(out, x) < 1e-14 * cond


def test_nearly_singular_bases_take_the_general_path():
    """Pivots below _PIVOT_RTOL of the diagonal (condition ~1e13 here) send the batch to the general
    path: the result is the general path's."""
    base = torch.cat([random_spd(10, seed=9), _with_eigenvalues([1e-13, 1.0, 2.0], n=5, seed=10)])
    u = random_symmetric(15, seed=11, scale=1e-14)
    assert torch.equal(spd.exp_map(base, u), _general(base, u))


@pytest.mark.parametrize("c", [2.0**-500, 2.0**-26, 2.0**26, 2.0**500])
def test_scaled_inputs(c, fused_only):
    """exp_map(c S, c U) = c exp_map(S, U) exactly for c a power of 4 (the factor's entries scale by
    sqrt(c) and the whitened tangent not at all), also at entries of size 1e-150 and 1e150."""
    base, u = random_spd(200, seed=12), random_symmetric(200, seed=13)
    ref = spd.exp_map(base, u)
    assert torch.equal(spd.exp_map(c * base, c * u), c * ref)
    assert _relerr(ref, _general_values(base, u)) < 1e-13
    # and at scales that are not powers of two, to rounding amplified by the base's conditioning
    d = 0.7 * c
    assert bool((_relerrs(spd.exp_map(d * base, d * u), d * ref) < 1e-14 * torch.linalg.cond(base)).all())


def test_zero_tiny_and_scalar_tangents(fused_only):
    base = random_spd(100, seed=14, spread=1.0)
    for scale in (0.0, 1e-150, 1e-20):
        u = scale * random_symmetric(100, seed=15)
        assert _relerr(spd.exp_map(base, u), base) < 1e-14
    # u = c base: the whitened tangent is c I (a triple eigenvalue): exp_map = e^c base
    c = torch.linspace(-3.0, 3.0, 100, dtype=F64)[:, None, None]
    assert _relerr(spd.exp_map(base, c * base), torch.exp(c) * base) < 1e-14


def test_unreliable_matrices_are_recomputed_with_the_general_path(monkeypatch):
    """Whitened tangents beyond the closed form's range (1e150) or overflowing exp (1e3) are
    recomputed matrix by matrix; the others keep the fused result."""
    base, u = random_spd(20, seed=16), random_symmetric(20, seed=17)
    u[3] *= 1e150
    u[5] *= 1e3
    calls = []
    general = riemann._exp_map_general

    def spy(b, v):
        calls.append(b.shape[0])
        return general(b, v)

    monkeypatch.setattr(riemann, "_exp_map_general", spy)
    out = spd.exp_map(base, u)
    monkeypatch.undo()
    assert calls == [2]
    ref = _general(base, u)
    assert torch.equal(torch.isfinite(out), torch.isfinite(ref))
    assert not bool(torch.isfinite(out[5]).all())
    keep = torch.ones(20, dtype=torch.bool)
    keep[[3, 5]] = False
    assert _relerr(out[keep], ref[keep]) < 1e-13
    assert torch.allclose(out[3], ref[3], rtol=1e-13, atol=0, equal_nan=True)


# ----------------------------------------------------------------------------------------------
# shapes and types


def test_broadcasting_and_input_types(fused_only):
    base, u = random_spd(20, seed=18), random_symmetric(20, seed=19)
    cases = [
        (base[0], u),
        (base, u[0]),
        (base[:1], random_symmetric(4, 5, seed=20)),
        (base[0], u[0]),
        (base.mT, u.mT),  # non-contiguous
        (base.float(), u.float()),
        (base[0].tolist(), u[0].numpy()),
    ]
    for b, v in cases:
        out = spd.exp_map(b, v)
        ref = _general_values(
            *torch.broadcast_tensors(torch.as_tensor(b, dtype=F64), torch.as_tensor(v, dtype=F64))
        )
        assert out.shape == ref.shape and out.dtype == F64
        assert _relerr(out, ref) < 1e-13


def test_empty_other_sizes_and_autograd_take_the_general_path():
    assert spd.exp_map(torch.empty(0, 3, 3, dtype=F64), torch.empty(0, 3, 3, dtype=F64)).shape == (0, 3, 3)
    base, u = random_spd(5, d=4, seed=21), random_symmetric(5, d=4, seed=22)
    assert torch.equal(spd.exp_map(base, u), _general(base, u))
    base, u = random_spd(5, seed=23).requires_grad_(), random_symmetric(5, seed=24)
    out = spd.exp_map(base, u)
    assert out.requires_grad
    out.sum().backward()
    assert base.grad is not None and bool(torch.isfinite(base.grad).all())
    with torch.no_grad():
        assert _relerr(spd.exp_map(base, u), _general(base.detach(), u)) < 1e-13


# ----------------------------------------------------------------------------------------------
# validation: the errors and messages of the general path


def _bad_inputs():
    base, u = random_spd(8, seed=25), random_symmetric(8, seed=26)
    cases = {}
    x = u.clone()
    x[3, 0, 1] += 1e-3
    cases["u not symmetric"] = (base, x, r"u\[3\] is not symmetric \(largest \|x - x\^T\| entry 0.001\)")
    x = 1e6 * u
    x[5, 1, 2] += 0.1  # about 5e-8 of the matrix's scale: above the relative tolerance (per-matrix check)
    cases["large u not symmetric"] = (base, x, r"u\[5\] is not symmetric")
    b = base.clone()
    b[6] = torch.diag(torch.tensor([1.0, -1.0, 2.0], dtype=F64))
    cases["indefinite base"] = (b, u, r"base\[6\] is not positive definite \(smallest eigenvalue -1")
    b = base.clone()
    b[2] = torch.diag(torch.tensor([1.0, 0.0, 2.0], dtype=F64))
    cases["singular base"] = (b, u, r"base\[2\] is not positive definite \(smallest eigenvalue 0")
    b = base.clone()
    b[1, 1, 1] = float("nan")
    cases["NaN base"] = (b, u, r"base\[1\] contains NaN or inf")
    x = u.clone()
    x[4, 0, 2] = float("inf")
    cases["inf in the upper triangle of u"] = (base, x, r"u\[4\] contains NaN or inf")
    x = u.clone()
    x[7, 2, 0] = float("-inf")
    cases["-inf in the lower triangle of u"] = (base, x, r"u\[7\] contains NaN or inf")
    b = base.clone()
    b[6] = torch.diag(torch.tensor([1.0, -1.0, 2.0], dtype=F64))
    x = u.clone()
    x[0, 0, 0] = float("nan")
    cases["indefinite base and NaN u: base first"] = (b, x, r"base\[6\] is not positive definite")
    return cases


@pytest.mark.parametrize("case", list(_bad_inputs()))
def test_invalid_inputs_raise_the_errors_of_the_general_path(case):
    base, u, message = _bad_inputs()[case]
    with pytest.raises(NotSPDError, match=message):
        spd.exp_map(base, u)
    assert _error(lambda: spd.exp_map(base, u)) == _error(lambda: _general(base, u))


def test_shape_errors():
    with pytest.raises(ShapeError, match="base must be a"):
        spd.exp_map(torch.ones(3, 2, dtype=F64), torch.ones(3, 3, dtype=F64))
    with pytest.raises(ShapeError, match="u must be a"):
        spd.exp_map(torch.eye(3, dtype=F64), torch.ones(3, 2, dtype=F64))


def test_asymmetry_within_the_tolerance_is_accepted(fused_only):
    base, u = random_spd(10, seed=27), random_symmetric(10, seed=28)
    x = u.clone()
    x[2, 0, 1] += 5e-9  # below SYMMETRY_RTOL * max(1, max |u|)
    b = 1e6 * base
    b[4, 2, 1] *= 1 + 1e-12  # relative to its scale 1e6
    out = spd.exp_map(b, x)
    assert _relerr(out, _general_values(0.5 * (b + b.mT), 0.5 * (x + x.mT))) < 1e-13


def test_without_validation_the_general_path_handles_invalid_inputs():
    base, u = random_spd(8, seed=29), random_symmetric(8, seed=30)
    x = u.clone()
    x[3, 0, 1] += 1.0  # not symmetric: the symmetric part is used, as before
    assert _relerr(spd.exp_map(base, x, validate=False), _general(base, x, validate=False)) < 1e-13
    b = base.clone()
    b[6] = torch.diag(torch.tensor([1.0, -1.0, 2.0], dtype=F64))
    err = _error(lambda: spd.exp_map(b, u, validate=False))
    assert err is not None and err == _error(lambda: _general(b, u, validate=False))
