"""The torque-aware guidance objective B_T = J T^-2 J^T and its identities."""

from dataclasses import replace

import pytest
import torch

from manidp.errors import InvalidInputError
from manidp.manipulability import objective_ellipsoid, objective_weights
from manidp.robot import DualArm
from manidp.robot.aloha import TORQUE_LIMITS
from manidp.spd.riemann import distance_sq


@pytest.fixture(scope="module")
def arm():
    return DualArm.aloha()


def _q(arm, n=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    return arm.home + 0.3 * torch.randn(n, 14, dtype=torch.float64, generator=g)


def _with_torque(arm, torque):
    return replace(arm, limits=replace(arm.limits, torque=torque))


def _tau_bar(arm):
    return float(torch.exp(torch.log(arm.limits.torque).mean()))


def test_the_robot_own_torque_limits_are_used(arm):
    assert objective_weights(arm, "bme") is None
    torque = torch.tensor([TORQUE_LIMITS, TORQUE_LIMITS], dtype=torch.float64)
    assert torch.equal(arm.limits.torque, torque)
    assert torch.allclose(
        objective_weights(arm, "torque_bme"), _tau_bar(arm) / torque.reshape(-1), rtol=1e-15
    )
    q = _q(arm)
    jl, jr = arm.jacobians(q)
    t_inv = 1.0 / arm.limits.torque  # (2, 6)
    expected = 0.25 * sum(
        (j[..., :3, :] * ti) @ (j[..., :3, :] * ti).mT for j, ti in ((jl, t_inv[0]), (jr, t_inv[1]))
    )
    got = objective_ellipsoid(arm, q, "bam", "torque_bme")
    assert torch.allclose(got, _tau_bar(arm) ** 2 * expected, rtol=1e-12, atol=0)


@pytest.mark.parametrize("kind", ["bam", "brm"])
@pytest.mark.parametrize("c", [1.0, 7.0])
def test_equal_torque_limits_give_the_plain_objective(arm, kind, c):
    q = _q(arm)
    uniform = _with_torque(arm, torch.full((2, 6), c, dtype=torch.float64))
    assert torch.equal(
        objective_ellipsoid(uniform, q, kind, "torque_bme"), objective_ellipsoid(arm, q, kind, "bme")
    )


@pytest.mark.parametrize("kind", ["bam", "brm"])
def test_the_normalisation_keeps_the_distance(arm, kind):
    """B_T = tau_bar^2 J T^-2 J^T: d^2 between two of them is d^2 of the unnormalised pair."""
    q, q2 = _q(arm), _q(arm, seed=1)
    t_inv = torch.cat([1.0 / arm.limits.torque[0], 1.0 / arm.limits.torque[1]])
    raw = arm.bam if kind == "bam" else arm.brm
    a, b = raw(q, w=t_inv), raw(q2, w=t_inv)
    assert float(a.abs().max()) < 1e-3  # N^-2 units: far below the plain ellipsoid's scale
    assert torch.allclose(
        distance_sq(
            objective_ellipsoid(arm, q, kind, "torque_bme"), objective_ellipsoid(arm, q2, kind, "torque_bme")
        ),
        distance_sq(a, b),
        rtol=1e-9,
    )


def test_inverse_is_the_torque_bounded_force_ellipsoid(arm):
    """(J T^-2 J^T)^-1 is the force ellipsoid with W = T, and d^2 is the same on the inverses."""
    q = _q(arm)
    torque = arm.limits.torque
    m_t = arm.velocity_ellipsoid(q, w="inverse_torque_limits")
    m_f = arm.force_ellipsoid(q, w=torch.cat([torque[0], torque[1]]))
    for a, b in zip(m_t, m_f, strict=True):
        assert torch.allclose(torch.linalg.inv(a), b, rtol=1e-8, atol=0)
    b_t = objective_ellipsoid(arm, q, "bam", "torque_bme")
    assert torch.allclose(b_t, _tau_bar(arm) ** 2 * 0.25 * (m_t[0] + m_t[1]), rtol=1e-12, atol=0)
    target = objective_ellipsoid(arm, _q(arm, seed=2), "bam", "torque_bme")
    assert torch.allclose(
        distance_sq(b_t, target), distance_sq(torch.linalg.inv(b_t), torch.linalg.inv(target)), rtol=1e-8
    )


def test_boundary_force_needs_exactly_the_torque_limits(arm):
    """A force f = (u^T M_T u)^-1/2 u of one arm needs joint torques tau = J_v^T f with ||T^-1 tau|| = 1."""
    q = _q(arm, n=3)
    jl, _ = arm.jacobians(q)
    m_t, _ = arm.velocity_ellipsoid(q, w="inverse_torque_limits")
    u = torch.nn.functional.normalize(torch.randn(3, 3, dtype=torch.float64), dim=-1)
    f = u * (u[..., None, :] @ m_t @ u[..., :, None]).squeeze(-1).rsqrt()
    tau = (jl[..., :3, :].mT @ f[..., None]).squeeze(-1)
    assert torch.allclose(
        (tau / arm.limits.torque[0]).norm(dim=-1), torch.ones(3, dtype=torch.float64), rtol=1e-10
    )


def test_robot_without_torque_limits_and_unknown_objectives_are_refused(arm):
    bare = _with_torque(arm, None)
    with pytest.raises(InvalidInputError, match="torque limits; robot 'aloha' has none") as err:
        objective_ellipsoid(bare, _q(arm), "bam", "torque_bme")
    assert "\n" not in str(err.value)
    assert torch.equal(
        objective_ellipsoid(bare, _q(arm), "bam", "bme"), objective_ellipsoid(arm, _q(arm), "bam")
    )
    with pytest.raises(InvalidInputError, match="positive finite"):
        objective_weights(_with_torque(arm, torch.zeros(2, 6, dtype=torch.float64)), "torque_bme")
    with pytest.raises(InvalidInputError, match="objective must be one of"):
        objective_ellipsoid(arm, _q(arm), "bam", "speed_bme")
