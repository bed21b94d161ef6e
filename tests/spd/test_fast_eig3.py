"""The closed-form 3x3 path of `manidp.spd.functions` against `torch.linalg.eigh`."""

import math

import pytest
import torch

from manidp import spd
from manidp.spd.functions import (
    EIGENVALUE_FLOOR,
    SymmetricEig,
    apply_eigen,
    expm,
    logm,
    powm,
    spectrum3,
    sqrtm,
    sqrtm_and_invsqrtm,
)
from tests.conftest import random_spd, random_symmetric


@pytest.fixture(autouse=True)
def closed_form_for_any_batch(monkeypatch):
    """The closed form is used from FAST3_MIN_BATCH matrices on; these tests check it on small ones."""
    from manidp.spd import functions

    monkeypatch.setattr(functions, "FAST3_MIN_BATCH", 0)


F64 = torch.float64


def _rotations(n: int, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return torch.linalg.qr(torch.randn(n, 3, 3, generator=gen, dtype=F64))[0]


def _with_eigenvalues(eigs, n: int = 20, seed: int = 0) -> torch.Tensor:
    """Q diag(eigs) Q^T for n random rotations Q (eigs (3,) or (n, 3))."""
    q = _rotations(n, seed)
    w = torch.as_tensor(eigs, dtype=F64).expand(n, 3)
    x = (q * w.unsqueeze(-2)) @ q.mT
    return 0.5 * (x + x.mT)


def _relerr(x: torch.Tensor, ref: torch.Tensor) -> float:
    """max over the batch of max |x - ref| / max |ref|."""
    scale = ref.flatten(-2).abs().amax(-1).clamp_min(1e-300)
    return float(((x - ref).flatten(-2).abs().amax(-1) / scale).max())


SPD_FUNCTIONS = [
    ("log", logm, torch.log),
    ("sqrt", sqrtm, torch.sqrt),
    ("invsqrt", lambda x: powm(x, -0.5), torch.rsqrt),
    ("power 0.3", lambda x: powm(x, 0.3), lambda w: w**0.3),
    ("exp", expm, torch.exp),
]


def _check_all(x: torch.Tensor, tol: float, exp: bool = True) -> None:
    for name, fast, scalar in SPD_FUNCTIONS:
        if name == "exp" and not exp:
            continue
        err = _relerr(fast(x), apply_eigen(x, scalar))
        assert err < tol, f"{name}: relative error {err:.2e}"


REPEATED = {
    "c I": [2.5, 2.5, 2.5],
    "tiny c I": [3e-7, 3e-7, 3e-7],
    "(a, a, b), b > a": [0.5, 0.5, 4.0],
    "(a, b, b), b > a": [0.5, 4.0, 4.0],
    "nearly repeated pair (1e-9)": [0.5, 2.0, 2.0 * (1 + 1e-9)],
    "nearly repeated low pair (1e-9)": [0.5, 0.5 * (1 + 1e-9), 2.0],
    "nearly triple (1e-9)": [3.0, 3.0 * (1 + 1e-9), 3.0 * (1 + 2e-9)],
    "scale 1e-8": [1e-8, 3e-8, 7e-8],
    "scale 1e8": [1e8, 3e8, 7e8],
    "ill-conditioned (1e6)": [1e-3, 2e-3, 1e3],
}


def test_random_spd_matches_eigh():
    # the reference is itself about 1e-13 off: on the worst of these matrices (invsqrt, index 484)
    # LAPACK's eigh is 9.2e-14 from the exact result (mpmath, 40 digits) and the closed form 1.1e-13,
    # 1.5e-13 apart on this machine's LAPACK; 3e-13 bounds the two errors together
    _check_all(random_spd(500, seed=1, spread=1.5), tol=3e-13)


@pytest.mark.parametrize("scale", [0.1, 3.0, 20.0])
def test_expm_of_indefinite_matches_eigh(scale):
    x = random_symmetric(500, seed=2, scale=scale)
    assert _relerr(expm(x), apply_eigen(x, torch.exp)) < 1e-13


@pytest.mark.parametrize("case", list(REPEATED))
def test_repeated_near_repeated_and_scaled(case):
    eigs = REPEATED[case]
    x = _with_eigenvalues(eigs, seed=3)
    # accuracy like eigh's: eps * ||x|| for eigenvalues, eps * condition number for log / roots
    cond = max(eigs) / min(eigs)
    _check_all(x, tol=1e-13 * cond, exp=max(eigs) < 100)
    lam = SymmetricEig(x).eigenvalues.sort(-1).values
    expected = torch.as_tensor(eigs, dtype=F64).expand_as(lam)
    assert torch.allclose(lam, expected, rtol=0, atol=1e-14 * max(eigs))


def test_exactly_repeated_eigenvalues_give_exact_functions():
    """f(c I) = f(c) I, and f(Q diag(a, a, b) Q^T) = Q diag(f(a), f(a), f(b)) Q^T."""
    c = torch.tensor([1e-6, 0.3, 2.0, 50.0], dtype=F64)
    x = c[:, None, None] * torch.eye(3, dtype=F64)
    assert torch.equal(logm(x), torch.log(c)[:, None, None] * torch.eye(3, dtype=F64))
    assert torch.equal(expm(x), torch.exp(c)[:, None, None] * torch.eye(3, dtype=F64))
    q = _rotations(30, seed=4)
    for eigs in ([0.5, 0.5, 4.0], [0.5, 4.0, 4.0]):
        w = torch.tensor(eigs, dtype=F64)
        x = (q * w) @ q.mT
        expected = (q * torch.log(w)) @ q.mT
        assert torch.allclose(logm(x), expected, rtol=0, atol=1e-14)
        expected = (q * torch.exp(w)) @ q.mT
        assert torch.allclose(expm(x), expected, rtol=0, atol=1e-14 * math.exp(4.0))


def test_eigenvalues_match_eigvalsh():
    x = torch.cat([random_spd(300, seed=5, spread=2.0), random_symmetric(300, seed=6, scale=5.0)])
    lam = spectrum3(x).eigenvalues
    ref = torch.linalg.eigvalsh(x)
    norm = ref.abs().amax(-1, keepdim=True)
    assert bool((lam[..., 1:] >= lam[..., :-1]).all())
    assert float(((lam - ref) / norm).abs().max()) < 1e-14


def test_graded_matrices_keep_the_relative_accuracy_of_the_smallest_eigenvalue():
    """D R D, R a well-conditioned correlation matrix, D = diag(1, 0.1, 0.01) (cond ~1e5): the
    smallest eigenvalue is relatively accurate (as with eigh), through det(x) / (l2 l3)."""
    r = random_spd(300, seed=18)
    d = torch.sqrt(torch.diagonal(r, dim1=-2, dim2=-1))
    r = r / d[..., :, None] / d[..., None, :]
    scale = torch.tensor([1.0, 0.1, 0.01], dtype=F64)
    x = scale[:, None] * r * scale[None, :]
    lam, ref = spectrum3(x).eigenvalues, torch.linalg.eigvalsh(x)
    assert float(((lam - ref) / ref).abs().max()) < 1e-12
    assert _relerr(logm(x), apply_eigen(x, torch.log)) < 1e-12


def test_reconstruction():
    """V diag(lambda) V^T == x (as the power-1 matrix function), x^1/2 x^1/2 == x, exp(log x) == x.

    Each function is as accurate as the eigh path, but compositions do not share eigenvectors
    (whose errors cancel in the eigh path), so round trips hold to about eps * condition number.
    """
    x = torch.cat([random_spd(200, seed=7), _with_eigenvalues([0.5, 0.5, 4.0], 20, seed=8)])
    assert torch.allclose(powm(x, 1.0), x, rtol=0, atol=1e-13)
    half, ihalf = sqrtm_and_invsqrtm(x)
    assert torch.allclose(half @ half, x, rtol=0, atol=1e-12)
    assert torch.allclose(half @ ihalf, torch.eye(3, dtype=F64).expand_as(x), rtol=0, atol=2e-12)
    assert torch.allclose(expm(logm(x)), x, rtol=0, atol=1e-11)
    indefinite = random_symmetric(200, seed=9)
    assert torch.allclose(logm(expm(indefinite)), indefinite, rtol=0, atol=1e-12)


def test_scaling_identities():
    x = random_spd(100, seed=10)
    eye = torch.eye(3, dtype=F64)
    for c in (1e-8, 1e8):
        assert torch.allclose(logm(c * x), logm(x) + math.log(c) * eye, rtol=0, atol=1e-12)
        assert torch.allclose(sqrtm(c * x), math.sqrt(c) * sqrtm(x), rtol=1e-13, atol=0)


def test_extreme_scales_and_singular_fall_back_to_eigh():
    """Outside the closed form's range the eigh path takes over, with its clamping of eigenvalues
    at EIGENVALUE_FLOOR for log / roots."""
    x = random_spd(10, seed=11)
    for c in (1e-120, 1e120):
        y = c * x
        assert _relerr(sqrtm(y), apply_eigen(y, lambda w: torch.sqrt(w.clamp_min(EIGENVALUE_FLOOR)))) < 1e-14
        assert _relerr(logm(y), apply_eigen(y, lambda w: torch.log(w.clamp_min(EIGENVALUE_FLOOR)))) < 1e-14
    assert _relerr(sqrtm(1e120 * x), 1e60 * sqrtm(x)) < 1e-14
    singular = _with_eigenvalues([0.0, 1.0, 2.0], n=5, seed=12)
    expected = apply_eigen(singular, lambda w: torch.log(w.clamp_min(EIGENVALUE_FLOOR)))
    assert torch.allclose(logm(singular), expected, rtol=0, atol=1e-12)


def test_batch_shapes_and_other_sizes():
    x = random_spd(2, 4, seed=13)
    assert logm(x).shape == (2, 4, 3, 3)
    assert torch.allclose(logm(x[1, 2]), logm(x)[1, 2], rtol=0, atol=1e-15)
    assert logm(torch.empty(0, 3, 3, dtype=F64)).shape == (0, 3, 3)
    for d in (1, 2, 6):
        y = random_spd(5, d=d, seed=14)
        assert torch.allclose(logm(y), apply_eigen(y, torch.log), rtol=0, atol=1e-13)


def test_autograd_inputs_keep_the_eigh_path():
    x = random_spd(4, seed=15).requires_grad_()
    logm(x).sum().backward()
    y = x.detach().clone().requires_grad_()
    apply_eigen(y, torch.log).sum().backward()
    assert torch.allclose(x.grad, y.grad, rtol=0, atol=1e-12)


def test_distance_gradients_match_the_eigh_formula():
    a, b = random_spd(50, seed=16), random_spd(50, seed=17)
    aa, bb = a.clone().requires_grad_(), b.clone().requires_grad_()
    spd.distance_sq(aa, bb).sum().backward()
    li = torch.linalg.inv(torch.linalg.cholesky(a))
    lam, v = torch.linalg.eigh(li @ b @ li.mT)
    u = v.mT @ li
    log_lam = torch.log(lam)
    assert torch.allclose(spd.distance_sq(a, b), log_lam.square().sum(-1), rtol=1e-13, atol=1e-14)
    assert torch.allclose(bb.grad, (u.mT * (2 * log_lam / lam).unsqueeze(-2)) @ u, rtol=0, atol=1e-11)
    assert torch.allclose(aa.grad, -(u.mT * (2 * log_lam).unsqueeze(-2)) @ u, rtol=0, atol=1e-11)
