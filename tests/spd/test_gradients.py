import pytest
import torch

from manidp import spd
from manidp.spd.functions import logm, powm
from tests.conftest import random_spd


def _closed_form_grad_b(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """d/dB ||logm(C)||^2 = 2 A^-1/2 logm(C) C^-1 A^-1/2, C = A^-1/2 B A^-1/2."""
    ih = powm(a, -0.5)
    c = ih @ b @ ih
    return 2 * ih @ logm(c) @ torch.linalg.inv(c) @ ih


def test_gradcheck_distance_sq():
    a = random_spd(3, seed=1).requires_grad_()
    b = random_spd(3, seed=2).requires_grad_()
    assert torch.autograd.gradcheck(lambda x, y: spd.distance_sq(x, y, validate=False), (a, b), atol=1e-6)


def test_gradient_matches_closed_form():
    a, b = random_spd(8, seed=3), random_spd(8, seed=4).requires_grad_()
    spd.distance_sq(a, b).sum().backward()
    assert torch.allclose(b.grad, _closed_form_grad_b(a, b.detach()), atol=1e-9)


def test_gradient_is_zero_and_finite_at_equal_matrices():
    a = random_spd(4, seed=5)
    b = a.clone().requires_grad_()
    a = a.clone().requires_grad_()
    spd.distance_sq(a, b).sum().backward()
    assert torch.isfinite(a.grad).all() and torch.isfinite(b.grad).all()
    assert torch.allclose(b.grad, torch.zeros_like(b), atol=1e-10)


@pytest.mark.parametrize("b_eigs", [(2.0, 2.0, 3.0), (2.0, 2.0, 2.0), (1.0, 1.0, 0.5)])
def test_gradient_exact_at_repeated_eigenvalues(b_eigs):
    q = torch.linalg.qr(torch.randn(3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(6)))[0]
    a = q @ torch.diag(torch.tensor([1.0, 1.0, 4.0], dtype=torch.float64)) @ q.mT
    b = torch.diag(torch.tensor(b_eigs, dtype=torch.float64)).requires_grad_()
    spd.distance_sq(a, b).backward()
    assert torch.isfinite(b.grad).all()
    assert torch.allclose(b.grad, _closed_form_grad_b(a, b.detach()), atol=1e-9)
    # central finite differences along symmetric directions
    for i, j in [(0, 0), (0, 1), (1, 2), (2, 2)]:
        e = torch.zeros(3, 3, dtype=torch.float64)
        e[i, j] = e[j, i] = 1.0
        h = 1e-6
        fd = (spd.distance_sq(a, b.detach() + h * e) - spd.distance_sq(a, b.detach() - h * e)) / (2 * h)
        assert torch.allclose((b.grad * e).sum(), fd, atol=1e-6)


def test_distance_reference_matches_distance_sq_and_its_gradient():
    a, b = random_spd(6, seed=9), random_spd(6, seed=10)
    ref = spd.DistanceReference(a)
    b1, b2 = b.clone().requires_grad_(), b.clone().requires_grad_()
    d1, d2 = ref.distance_sq(b1), spd.distance_sq(a, b2)
    assert torch.allclose(d1, d2, atol=1e-12)
    d1.sum().backward()
    d2.sum().backward()
    assert torch.allclose(b1.grad, b2.grad, atol=1e-12)
    assert torch.autograd.gradcheck(
        lambda x: ref.distance_sq(x, validate=False), (b.clone().requires_grad_(),)
    )
