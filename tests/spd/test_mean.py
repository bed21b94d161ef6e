import pytest
import torch

from manidp import spd
from manidp.errors import InvalidInputError, ShapeError
from manidp.spd.functions import expm, logm, powm, sqrtm
from tests.conftest import random_rotation, random_spd


def test_mean_of_commuting_matrices_is_log_euclidean():
    q = random_rotation(3, seed=1)
    w = torch.exp(torch.randn(6, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(2)))
    xs = q @ torch.diag_embed(w) @ q.mT
    weights = torch.tensor([1.0, 2.0, 0.5, 1.0, 3.0, 0.2], dtype=torch.float64)
    expected = expm((weights[:, None, None] * logm(xs)).sum(0) / weights.sum())
    assert torch.allclose(spd.mean(xs, weights), expected, atol=1e-10)


def test_mean_of_two_matrices_is_the_geometric_mean():
    a, b = random_spd(1, seed=3, spread=1.5)[0], random_spd(1, seed=4, spread=1.5)[0]
    ah, aih = sqrtm(a), powm(a, -0.5)
    geometric = ah @ sqrtm(aih @ b @ aih) @ ah
    assert torch.allclose(spd.mean(torch.stack([a, b])), geometric, atol=1e-10)


def test_mean_zeroes_the_riemannian_gradient_and_is_equivariant():
    xs = random_spd(10, seed=5, spread=1.0)
    m = spd.mean(xs)
    assert spd.log_map(m, xs).sum(0).abs().max() < 1e-10
    g = torch.randn(3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(6))
    assert torch.allclose(spd.mean(g @ xs @ g.mT), g @ m @ g.mT, atol=1e-9)


def test_batched_mean_matches_individual_means():
    xs = random_spd(4, 6, seed=7)
    batched = spd.mean(xs)
    assert torch.allclose(batched[2], spd.mean(xs[2]), atol=1e-12)


def test_weights_are_checked():
    xs = random_spd(3, seed=8)
    with pytest.raises(ShapeError, match="weights must have shape"):
        spd.mean(xs, torch.ones(4))
    with pytest.raises(InvalidInputError, match="non-negative"):
        spd.mean(xs, torch.tensor([1.0, -1.0, 1.0]))
    with pytest.raises(InvalidInputError, match="positive sum"):
        spd.mean(xs, torch.zeros(3))
