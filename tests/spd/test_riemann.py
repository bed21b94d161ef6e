import numpy as np
import pytest
import scipy.linalg
import torch

from manidp import spd
from manidp.errors import NotSPDError, ShapeError
from tests.conftest import random_spd, random_symmetric


@pytest.mark.parametrize("d", [2, 3, 6])
def test_exp_inverts_log(d):
    s, x = random_spd(50, d=d, seed=1), random_spd(50, d=d, seed=2)
    assert torch.allclose(spd.exp_map(s, spd.log_map(s, x)), x, atol=1e-10, rtol=0)


def test_log_inverts_exp():
    s, u = random_spd(50, seed=3), random_symmetric(50, seed=4, scale=0.5)
    assert torch.allclose(spd.log_map(s, spd.exp_map(s, u)), u, atol=1e-10, rtol=0)


def test_log_map_at_identity_is_matrix_log():
    x = random_spd(10, seed=5)
    expected = torch.stack([torch.from_numpy(scipy.linalg.logm(m.numpy()).real) for m in x])
    assert torch.allclose(spd.log_map(torch.eye(3, dtype=torch.float64), x), expected, atol=1e-10)


def test_distance_matches_scipy_definition():
    a, b = random_spd(20, seed=6), random_spd(20, seed=7)
    expected = []
    for am, bm in zip(a.numpy(), b.numpy(), strict=True):
        ih = scipy.linalg.fractional_matrix_power(am, -0.5).real
        expected.append(np.linalg.norm(scipy.linalg.logm(ih @ bm @ ih).real, "fro"))
    assert np.allclose(spd.distance(a, b).numpy(), expected, atol=1e-9)


def test_distance_is_norm_of_log_in_the_metric():
    a, b = random_spd(20, seed=8), random_spd(20, seed=9)
    u = spd.log_map(a, b)
    assert torch.allclose(spd.inner(a, u, u), spd.distance_sq(a, b), atol=1e-9)


def test_distance_invariances():
    a, b = random_spd(40, seed=10, spread=2.0), random_spd(40, seed=11, spread=2.0)
    g = torch.randn(40, 3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(12))
    d = spd.distance(a, b)
    assert torch.allclose(spd.distance(b, a), d, atol=1e-9)
    assert torch.allclose(spd.distance(g @ a @ g.mT, g @ b @ g.mT), d, atol=1e-9)
    assert torch.allclose(spd.distance(torch.linalg.inv(a), torch.linalg.inv(b)), d, atol=1e-9)
    assert torch.allclose(spd.distance(7.5 * a, 7.5 * b), d, atol=1e-9)
    assert torch.allclose(spd.distance(a, a), torch.zeros(40, dtype=torch.float64), atol=1e-7)


def test_frobenius_norm_of_log_map_is_not_invariant():
    """The reason the affine-invariant distance is used: ||Log_A(B)||_F changes under scaling."""
    a, b = random_spd(1, seed=13)[0], random_spd(1, seed=14)[0]
    f1 = torch.linalg.norm(spd.log_map(a, b))
    f2 = torch.linalg.norm(spd.log_map(3 * a, 3 * b))
    assert not torch.allclose(f1, f2, rtol=1e-3)


def test_transport_maps_log_to_minus_log_and_keeps_inner_product():
    a, b = random_spd(30, seed=15), random_spd(30, seed=16)
    moved = spd.transport(a, b, spd.log_map(a, b))
    assert torch.allclose(moved, -spd.log_map(b, a), atol=1e-10)
    u, v = random_symmetric(30, seed=17), random_symmetric(30, seed=18)
    tu, tv = spd.transport(a, b, u), spd.transport(a, b, v)
    assert torch.allclose(spd.inner(b, tu, tv), spd.inner(a, u, v), atol=1e-9)


def test_transport_to_itself_is_identity():
    a, u = random_spd(10, seed=19), random_symmetric(10, seed=20)
    assert torch.allclose(spd.transport(a, a, u), u, atol=1e-10)


def test_geodesic_end_points_and_midpoint_distance():
    a, b = random_spd(10, seed=21), random_spd(10, seed=22)
    assert torch.allclose(spd.geodesic(a, b, 0.0), a, atol=1e-10)
    assert torch.allclose(spd.geodesic(a, b, 1.0), b, atol=1e-9)
    mid = spd.geodesic(a, b, 0.5)
    assert torch.allclose(spd.distance(a, mid), 0.5 * spd.distance(a, b), atol=1e-9)


def test_broadcasting_over_leading_dimensions():
    base = random_spd(1, seed=23)
    x = random_spd(4, 5, seed=24)
    assert spd.log_map(base, x).shape == (4, 5, 3, 3)
    assert spd.distance_sq(base[0], x).shape == (4, 5)


def test_numpy_input_is_accepted():
    a, b = random_spd(3, seed=25), random_spd(3, seed=26)
    assert torch.allclose(spd.distance(a.numpy(), b.numpy()), spd.distance(a, b))


@pytest.mark.parametrize(
    ("matrix", "message"),
    [
        (torch.ones(3, 2, dtype=torch.float64), "square"),
        (torch.tensor([[1.0, 2.0], [0.0, 1.0]]), "not symmetric"),
        (torch.tensor([[1.0, 2.0], [2.0, 1.0]]), "not positive definite"),
        (torch.tensor([[1.0, float("nan")], [float("nan"), 1.0]]), "NaN"),
        (torch.tensor([[float("inf"), 0.0], [0.0, 1.0]]), "NaN or inf"),
    ],
)
def test_bad_matrices_raise_clear_errors(matrix, message):
    with pytest.raises((NotSPDError, ShapeError), match=message):
        spd.log_map(torch.eye(matrix.shape[-1], dtype=torch.float64), matrix)


def test_error_names_the_offending_batch_index():
    x = random_spd(5, d=2, seed=27)
    x[3] = torch.tensor([[1.0, 0.0], [0.0, -1.0]])
    with pytest.raises(NotSPDError, match=r"x\[3\] is not positive definite \(smallest eigenvalue -1"):
        spd.check_spd(x, "x")


def test_is_spd_mask():
    x = random_spd(4, d=2, seed=28)
    x[1] = torch.tensor([[1.0, 0.0], [0.0, -1.0]])
    x[2, 0, 0] = float("nan")
    assert spd.is_spd(x).tolist() == [True, False, False, True]


def test_nearest_spd_fixes_indefinite_and_keeps_spd():
    x = random_spd(5, seed=29)
    assert torch.allclose(spd.nearest_spd(x), x, atol=1e-12)
    bad = torch.diag(torch.tensor([1.0, -0.5, 0.2], dtype=torch.float64))
    fixed = spd.nearest_spd(bad, 1e-3)
    assert bool(spd.is_spd(fixed))
    assert torch.allclose(torch.linalg.eigvalsh(fixed), torch.tensor([1e-3, 0.2, 1.0], dtype=torch.float64))
