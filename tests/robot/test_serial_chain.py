import math

import pytest
import torch

from manidp.data.synthetic_bme import synthetic_arms
from manidp.errors import InvalidInputError, ShapeError
from manidp.robot import DHChain, DHJoint


def _numeric_jacobian(chain: DHChain, q: torch.Tensor, h: float = 1e-6) -> torch.Tensor:
    cols = []
    for i in range(chain.n_joints):
        e = torch.zeros_like(q)
        e[i] = h
        tp, tm = chain.fk(q + e), chain.fk(q - e)
        v = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
        r_dot = (tp[:3, :3] - tm[:3, :3]) / (2 * h)
        w_hat = r_dot @ chain.fk(q)[:3, :3].T
        cols.append(torch.cat([v, torch.stack([w_hat[2, 1], w_hat[0, 2], w_hat[1, 0]])]))
    return torch.stack(cols, -1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jacobian_matches_finite_differences(seed):
    chain = DHChain(
        [
            DHJoint(0.2234, 0.0, math.pi / 2),
            DHJoint(0.0, -0.28, 0.0, -math.pi / 2),
            DHJoint(0.0, -0.225, 0.0),
            DHJoint(0.1175, 0.0, math.pi / 2, -math.pi / 2),
            DHJoint(0.12, 0.0, -math.pi / 2),
            DHJoint(0.088, 0.0, 0.0),
        ],
        tool=torch.tensor([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.2], [0, 0, 0, 1]], dtype=torch.float64),
    )
    q = torch.randn(6, dtype=torch.float64, generator=torch.Generator().manual_seed(seed))
    assert torch.allclose(chain.jacobian(q), _numeric_jacobian(chain, q), atol=1e-8)


def test_batched_jacobian_matches_single():
    left, _ = synthetic_arms()
    q = torch.randn(4, 5, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    jac = left.jacobian(q)
    assert jac.shape == (4, 5, 6, 3)
    assert torch.allclose(jac[2, 1], left.jacobian(q[2, 1]))


def test_planar_two_link_closed_form():
    chain = DHChain([DHJoint(0.0, 0.5, 0.0), DHJoint(0.0, 0.3, 0.0)])
    q = torch.tensor([0.4, 0.9], dtype=torch.float64)
    x = 0.5 * math.cos(0.4) + 0.3 * math.cos(1.3)
    y = 0.5 * math.sin(0.4) + 0.3 * math.sin(1.3)
    assert torch.allclose(chain.fk(q)[:2, 3], torch.tensor([x, y], dtype=torch.float64))
    jv = chain.jacobian(q)[:2]
    expected = torch.tensor([[-y, -0.3 * math.sin(1.3)], [x, 0.3 * math.cos(1.3)]], dtype=torch.float64)
    assert torch.allclose(jv, expected, atol=1e-12)


def test_bad_joint_input():
    left, _ = synthetic_arms()
    with pytest.raises(ShapeError, match=r"\(\.\.\., 3\)"):
        left.fk(torch.zeros(4))
    with pytest.raises(InvalidInputError, match="NaN"):
        left.fk(torch.tensor([0.0, float("nan"), 0.0]))
