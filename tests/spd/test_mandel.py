import math

import pytest
import torch

from manidp import spd
from manidp.errors import ShapeError
from tests.conftest import random_spd, random_symmetric


@pytest.mark.parametrize("d", [1, 2, 3, 5])
def test_mandel_is_an_isometry_and_invertible(d):
    u, v = random_symmetric(20, d=d, seed=1), random_symmetric(20, d=d, seed=2)
    mu, mv = spd.mandel(u), spd.mandel(v)
    assert mu.shape == (20, d * (d + 1) // 2)
    assert torch.allclose((mu * mv).sum(-1), (u @ v).diagonal(dim1=-2, dim2=-1).sum(-1), atol=1e-12)
    assert torch.allclose(spd.unmandel(mu), u, atol=1e-14)
    assert torch.allclose(spd.unvech(spd.vech(u)), u, atol=1e-14)


def test_mandel_order_is_diagonal_then_upper_row_major():
    x = torch.tensor([[1.0, 2.0, 3.0], [2.0, 4.0, 5.0], [3.0, 5.0, 6.0]], dtype=torch.float64)
    r2 = math.sqrt(2)
    assert torch.allclose(spd.mandel(x), torch.tensor([1, 4, 6, 2 * r2, 3 * r2, 5 * r2], dtype=torch.float64))
    assert spd.vech(x).tolist() == [1, 4, 6, 2, 3, 5]


def test_congruence_matrix_acts_on_mandel_vectors():
    a = torch.randn(7, 3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    u = random_symmetric(7, seed=4)
    t = spd.congruence_matrix(a)
    assert torch.allclose(t @ spd.mandel(u)[..., None], spd.mandel(a @ u @ a.mT)[..., None], atol=1e-12)


def test_rotation_acts_orthogonally_in_mandel_space():
    q = torch.linalg.qr(random_spd(1, seed=5)[0])[0]
    t = spd.congruence_matrix(q)
    assert torch.allclose(t @ t.mT, torch.eye(6, dtype=torch.float64), atol=1e-12)


def test_bad_vector_length():
    with pytest.raises(ShapeError, match="not d\\(d\\+1\\)/2"):
        spd.unmandel(torch.zeros(5, dtype=torch.float64))
