import math

import pytest
import torch

from manidp.errors import NotSPDError, ShapeError
from manidp.manipulability import mra
from tests.conftest import random_spd


def test_mra_is_one_for_an_exact_reproduction():
    x = random_spd(20, seed=1)
    assert float(mra(x, x)) == pytest.approx(1.0, abs=1e-12)


def test_mra_closed_form_for_scaled_profiles():
    """d^2(X, c X) = d log(c)^2 for d x d matrices."""
    x = random_spd(4, 30, seed=2)
    c = 1.3
    assert torch.allclose(
        mra(x, c * x), torch.full((4,), math.exp(-3 * math.log(c) ** 2), dtype=torch.float64)
    )


def test_mra_is_invariant_to_the_frame_and_units():
    x, y = random_spd(25, seed=3), random_spd(25, seed=4)
    g = torch.randn(3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(5))
    assert torch.allclose(mra(g @ x @ g.T, g @ y @ g.T), mra(x, y), atol=1e-10)
    assert torch.allclose(mra(1e-3 * x, 1e-3 * y), mra(x, y), atol=1e-10)


def test_mra_rejects_bad_input():
    x = random_spd(10, seed=6)
    bad = x.clone()
    bad[3] = -bad[3]
    with pytest.raises(NotSPDError, match=r"reproduction\[3\]"):
        mra(x, bad)
    with pytest.raises(ShapeError, match="profiles"):
        mra(x[0], x[0])
    with pytest.raises(ShapeError, match="broadcast"):
        mra(x, x[:4])
