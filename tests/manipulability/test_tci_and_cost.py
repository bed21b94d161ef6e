import math

import pytest
import torch

from manidp import spd
from manidp.errors import InvalidInputError, ShapeError
from manidp.manipulability import manipulability_cost, manipulability_cost_and_grad, tci
from manidp.robot import DualArm
from tests.conftest import random_spd


@pytest.fixture(scope="module")
def aloha() -> DualArm:
    return DualArm.aloha()


def test_tci_bounds_and_axes():
    m = random_spd(200, seed=1, spread=1.0)
    gen = torch.Generator().manual_seed(2)
    u = torch.randn(5, 3, dtype=torch.float64, generator=gen)
    eig = torch.linalg.eigvalsh(m)
    low = eig[:, 0] / eig[:, -1]
    for kind in ("velocity", "force"):
        value = tci(m, u, [kind] * 5)
        assert bool((value >= low - 1e-12).all()) and bool((value <= 1 + 1e-12).all())
    _, v = torch.linalg.eigh(m)
    major, minor = v[0, :, -1], v[0, :, 0]
    assert float(tci(m[0], major[None], ["velocity"])) == pytest.approx(1.0, abs=1e-12)
    assert float(tci(m[0], minor[None], ["velocity"])) == pytest.approx(float(low[0]), abs=1e-12)
    assert float(tci(m[0], minor[None], ["force"])) == pytest.approx(1.0, abs=1e-12)
    assert float(tci(m[0], major[None], ["force"])) == pytest.approx(float(low[0]), abs=1e-12)


def test_tci_weighted_mean_and_errors():
    m = random_spd(1, seed=3)[0]
    u = torch.eye(3, dtype=torch.float64)[:2]
    a, b = tci(m, u[:1], ["velocity"]), tci(m, u[1:], ["force"])
    assert torch.allclose(tci(m, u, ["velocity", "force"], weights=[0.25, 0.75]), 0.25 * a + 0.75 * b)
    with pytest.raises(InvalidInputError, match="kinds"):
        tci(m, u, ["velocity", "speed"])
    with pytest.raises(InvalidInputError, match="summing to 1"):
        tci(m, u, ["velocity", "force"], weights=[0.5, 0.6])
    with pytest.raises(ShapeError, match="directions"):
        tci(m, torch.ones(2, 2), ["velocity", "force"])


def _q(n: int, seed: int) -> torch.Tensor:
    return 0.5 * torch.randn(n, 14, dtype=torch.float64, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("kind", ["bam", "brm"])
def test_cost_gradient_matches_finite_differences(aloha, kind):
    q = _q(3, seed=4)
    target = (aloha.bam(_q(3, seed=5)) if kind == "bam" else aloha.brm(_q(3, seed=5))).detach()
    x = q.clone().requires_grad_()
    manipulability_cost(aloha, x, target, kind=kind).sum().backward()
    h = 1e-6
    for j in [0, 2, 5, 7, 9, 12]:
        e = torch.zeros_like(q)
        e[:, j] = h
        fd = (
            manipulability_cost(aloha, q + e, target, kind=kind)
            - manipulability_cost(aloha, q - e, target, kind=kind)
        ) / (2 * h)
        assert torch.allclose(x.grad[:, j], fd, atol=1e-6, rtol=1e-6)
    # grippers do not move the ellipsoids
    assert torch.equal(x.grad[:, [6, 13]], torch.zeros(3, 2, dtype=torch.float64))


def test_cost_is_zero_at_the_target_and_finite_when_stretched(aloha):
    q = _q(2, seed=6)
    target = aloha.bam(q).detach() + 1e-6 * torch.eye(3, dtype=torch.float64)
    assert torch.allclose(
        manipulability_cost(aloha, q, target), torch.zeros(2, dtype=torch.float64), atol=1e-12
    )
    stretched = torch.zeros(2, 14, dtype=torch.float64)
    # the ViperX forearm is offset (0.05955 m forward, 0.3 m up) from the shoulder: at this elbow
    # angle upper arm and forearm are aligned and each arm is (numerically) singular along its reach
    stretched[:, 2] = stretched[:, 9] = -math.atan2(0.3, 0.05955)
    for m in aloha.velocity_ellipsoid(stretched):
        eig = torch.linalg.eigvalsh(m)
        assert float((eig[..., 0] / eig[..., -1]).max()) < 1e-5
    for kind in ("bam", "brm"):
        x = stretched.clone().requires_grad_()
        cost = manipulability_cost(aloha, x, target, kind=kind)
        cost.sum().backward()
        assert bool(torch.isfinite(cost).all()) and bool(torch.isfinite(x.grad).all())


def test_closed_form_manipulability_jacobian_matches_autodiff(aloha):
    """dM/dq_k = dJ_k J^T + J dJ_k^T with dJ from the closed form, for one arm's velocity ellipsoid."""
    q = _q(1, seed=7)[0]
    arm_q = aloha.arm_joints(q)
    dj = aloha.chain.jacobian_derivative(arm_q)  # (2, 6, n, n): [..., :, i, j] = d col_i / d q_j
    jac = aloha.chain.jacobian(arm_q)
    dm = torch.einsum("arij,asi->arsj", dj, jac) + torch.einsum("ari,asij->arsj", jac, dj)  # (2, 6, 6, n)
    auto = torch.autograd.functional.jacobian(lambda x: aloha.velocity_ellipsoid(x, block="full")[0], q)
    left_cols = [0, 1, 2, 3, 4, 5]
    assert torch.allclose(dm[0], auto[..., left_cols], atol=1e-10)
    # and the gradient of d^2 by the DESIGN formula: -2 tr(M^-1 Log_M(M_hat) M^-1 dM/dq_k)
    m = jac[0, :3] @ jac[0, :3].T
    target = spd.exp_map(m, 0.2 * torch.eye(3, dtype=torch.float64))
    log = spd.log_map(m, target)
    minv = torch.linalg.inv(m)
    formula = -2 * torch.einsum("ij,jk,kl,lih->h", minv, log, minv, dm[0, :3, :3])
    x = q.clone().requires_grad_()
    spd.distance_sq(aloha.velocity_ellipsoid(x)[0], target).backward()
    assert torch.allclose(formula, x.grad[:6], atol=1e-9)


def test_cost_checks_its_inputs(aloha):
    with pytest.raises(ValueError, match="kind must be"):
        manipulability_cost(aloha, torch.zeros(14), torch.eye(3), kind="xyz")
    with pytest.raises(ValueError, match="not positive definite"):
        manipulability_cost(aloha, torch.zeros(14), -torch.eye(3))


@pytest.mark.parametrize("kind", ["bam", "brm"])
@pytest.mark.parametrize("weighted", [False, True])
def test_fused_cost_equals_autograd_through_the_ellipsoids(aloha, kind, weighted):
    q = _q(5, seed=11)
    w = torch.linspace(0.5, 1.5, 12, dtype=torch.float64) if weighted else None
    target = (aloha.bam(_q(5, seed=12)) if kind == "bam" else aloha.brm(_q(5, seed=12))).detach()
    x1, x2 = q.clone().requires_grad_(), q.clone().requires_grad_()
    fused = manipulability_cost(aloha, x1, target, kind=kind, w=w)
    b = aloha.bam(x2, w=w) if kind == "bam" else aloha.brm(x2, w=w)
    plain = spd.distance_sq(b + 1e-6 * torch.eye(3, dtype=torch.float64), target)
    assert torch.allclose(fused, plain, atol=1e-12)
    (fused * torch.arange(1.0, 6.0, dtype=torch.float64)).sum().backward()
    (plain * torch.arange(1.0, 6.0, dtype=torch.float64)).sum().backward()
    assert torch.allclose(x1.grad, x2.grad, atol=1e-10)


@pytest.mark.parametrize("kind", ["bam", "brm"])
@pytest.mark.parametrize("width", [14, 12])
def test_cost_and_grad_without_autograd_equals_autograd(aloha, kind, width):
    q = _q(4, seed=21)
    if width == 12:
        q = q[..., [0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]]  # the arm joints alone
    target = (aloha.bam(_q(4, seed=22)) if kind == "bam" else aloha.brm(_q(4, seed=22))).detach()
    x = q.clone().requires_grad_()
    manipulability_cost(aloha, x, target, kind=kind).sum().backward()
    value, grad = manipulability_cost_and_grad(aloha, q, target, kind=kind)
    assert grad.shape == q.shape
    assert torch.allclose(value, manipulability_cost(aloha, q, target, kind=kind), atol=1e-12)
    assert torch.allclose(grad, x.grad, atol=1e-10)
    if width == 14:
        assert torch.all(grad[..., [6, 13]] == 0)  # grippers do not move the ellipsoid


def test_transmission_ratios_closed_forms_and_capacity_tci():
    from manidp.manipulability import capacity_tci, transmission_ratios

    m_t = torch.diag(torch.tensor([4.0, 1.0, 0.25], dtype=torch.float64))
    m_s = torch.diag(torch.tensor([9.0, 1.0, 0.01], dtype=torch.float64))
    u = torch.eye(3, dtype=torch.float64)
    rho = transmission_ratios(m_t, m_s, u, ["force", "force", "velocity"])
    assert torch.allclose(rho, torch.tensor([0.5, 1.0, 0.1], dtype=torch.float64))
    assert float(capacity_tci(rho, [1.0, 0.5, 0.2])) == pytest.approx((0.5 + 1.0 + 0.5) / 3)
    assert float(capacity_tci(rho, [1.0, 0.5, 0.2], weights=[1.0, 0.0, 0.0])) == pytest.approx(0.5)
    with pytest.raises(InvalidInputError, match="demands"):
        capacity_tci(rho, [1.0, -1.0, 1.0])


def test_force_capacity_puts_the_joint_torques_on_the_limits_ellipsoid(aloha):
    from manidp.manipulability import transmission_ratios

    q = _q(3, seed=31)
    u = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]], dtype=torch.float64)
    tau_max = aloha.limits.torque[0]
    m_l, _ = aloha.velocity_ellipsoid(q, w="inverse_torque_limits")
    rho = transmission_ratios(m_l, m_l, u, ["force", "force"])  # (3, 2) N
    jl, _ = aloha.jacobians(q)
    for k in range(2):
        tau = jl[..., :3, :].mT @ (rho[:, k, None] * u[k])[..., None]  # tau = J^T f
        ones = torch.ones(3, dtype=torch.float64)
        assert torch.allclose(((tau.squeeze(-1) / tau_max) ** 2).sum(-1), ones, atol=1e-10)


def _planar_two_link(q1: float, q2: float, l1: float = 0.3, l2: float = 0.25) -> torch.Tensor:
    """Jacobian (2, 2) of a planar 2-link arm's tip, world frame, metres per radian."""
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    return torch.tensor(
        [[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]], dtype=torch.float64
    )


def test_capacity_margin_of_a_planar_two_link_arm_in_closed_form():
    """Along u the guaranteed force is (u^T J T^-2 J^T u)^-1/2; at q2 = pi/2, q1 = 0 (l1 = 0.3,
    l2 = 0.25) J^T x = (-l2, -l2) and J^T y = (l1, 0), so the force along x is
    (l2^2 / t1^2 + l2^2 / t2^2)^-1/2 and along y t1 / l1."""
    from manidp.manipulability import capacity_margin, capacity_tci, transmission_ratios

    t1, t2 = 40.0, 15.0
    j = _planar_two_link(0.0, math.pi / 2)
    m_t = j @ torch.diag(torch.tensor([t1**-2, t2**-2], dtype=torch.float64)) @ j.T
    u = torch.eye(2, dtype=torch.float64)
    rho = transmission_ratios(m_t, m_t, u, ["force", "force"])
    fx, fy = (0.25**2 / t1**2 + 0.25**2 / t2**2) ** -0.5, t1 / 0.3
    assert torch.allclose(rho, torch.tensor([fx, fy], dtype=torch.float64))
    # the margin is the weakest direction's ratio, uncapped; the capacity TCI caps it at 1
    demand = torch.tensor([fx / 2.0, fy / 2.5], dtype=torch.float64)  # capacity 2x and 2.5x the demand
    assert float(capacity_margin(rho, demand)) == pytest.approx(2.0)
    assert float(capacity_tci(rho, demand)) == pytest.approx(1.0)
    short = torch.tensor([fx * 2.0, fy / 2.5], dtype=torch.float64)  # x short by half
    assert float(capacity_margin(rho, short)) == pytest.approx(0.5)
    assert float(capacity_tci(rho, short)) == pytest.approx((0.5 + 1.0) / 2)
    # a stretched arm (q2 -> 0) gains force along its reach (x) and loses it across (y): the
    # margin, set by the weak direction, falls below 1 (J^T y = (l1 + l2, l2) cos-terms ~ 46 N)
    stretched = _planar_two_link(0.0, 0.05)
    m_s = stretched @ torch.diag(torch.tensor([t1**-2, t2**-2], dtype=torch.float64)) @ stretched.T
    rho_s = transmission_ratios(m_s, m_s, u, ["force", "force"])
    assert float(rho_s[0]) > float(rho[0])  # along the reach (x) it gains
    assert float(rho_s[1]) < float(rho[1]) and float(capacity_margin(rho_s, demand)) < 1.0
    batch = capacity_margin(torch.stack([rho, rho_s]), demand)
    assert batch.shape == (2,) and float(batch[0]) == pytest.approx(2.0)
    with pytest.raises(InvalidInputError, match="demands"):
        capacity_margin(rho, [1.0])
