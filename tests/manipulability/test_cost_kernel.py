"""The compiled guidance kernel against the torch reference `manipulability_cost_and_grad`."""

import numpy as np
import pytest
import torch

from manidp.errors import ShapeError
from manidp.manipulability import manipulability_cost_and_grad
from manidp.manipulability.cost_kernel import CostKernel, _eigh3
from manidp.robot import DualArm
from tests.conftest import random_spd


@pytest.fixture(scope="module", params=["aloha", "nova2_xtrainer"])
def robot(request) -> DualArm:
    return DualArm.named(request.param)


def _arm_q(robot: DualArm, *batch: int, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    q = robot.home + 0.4 * torch.randn(*batch, 14, generator=gen, dtype=torch.float64)
    return robot.arm_joints(q)  # (..., 2, n)


def _targets(robot: DualArm, kind: str, *batch: int, seed: int) -> torch.Tensor:
    q = _arm_q(robot, *batch, seed=seed).flatten(-2)
    return (robot.bam(q) if kind == "bam" else robot.brm(q)).detach()


@pytest.mark.parametrize("kind", ["bam", "brm"])
@pytest.mark.parametrize("w", [None, "speed_limits", "inverse_torque_limits"])
def test_kernel_equals_the_torch_cost_and_gradient(robot, kind, w):
    q = _arm_q(robot, 3, 5, seed=1)
    target = _targets(robot, kind, 3, 5, seed=2)
    value, grad = manipulability_cost_and_grad(robot, q.flatten(-2), target, kind=kind, w=w)
    chol_inv = torch.linalg.inv(torch.linalg.cholesky(target))
    k_value, k_grad = CostKernel(robot, kind, w=w)(q.numpy(), chol_inv.numpy())
    assert k_value.shape == (3, 5) and k_grad.shape == (3, 5, 2, robot.n_arm_joints)
    np.testing.assert_allclose(k_value, value.numpy(), rtol=1e-10, atol=1e-12)
    scale = np.abs(grad.numpy()).max()
    np.testing.assert_allclose(k_grad.reshape(3, 5, -1), grad.numpy(), rtol=0, atol=1e-10 * scale)


@pytest.mark.parametrize("kind", ["bam", "brm"])
def test_kernel_in_a_callers_layout_applies_the_chain_rule(robot, kind):
    """With a layout the kernel reads q = y[columns] * scale + bias and returns d/dy."""
    n = robot.n_arm_joints
    gen = np.random.default_rng(3)
    columns = np.array([*range(n), *range(n + 1, 2 * n + 1)])
    scale, bias = gen.uniform(0.2, 0.6, 2 * n), robot.arm_joints(robot.home).reshape(-1).numpy()
    y = gen.uniform(-1, 1, (2, 4, 2 * n + 2))
    target = _targets(robot, kind, 4, seed=4)  # one target per horizon step, shared by the batch
    chol_inv = torch.linalg.inv(torch.linalg.cholesky(target)).numpy()
    value, grad_y = CostKernel(robot, kind, layout=(columns, scale, bias))(y, chol_inv)
    q = torch.from_numpy(y[..., columns] * scale + bias).reshape(2, 4, 2, n)
    ref_value, ref_grad = CostKernel(robot, kind)(q.numpy(), chol_inv)
    np.testing.assert_allclose(value, ref_value, rtol=1e-12)
    np.testing.assert_allclose(
        grad_y[..., columns], ref_grad.reshape(2, 4, -1) * scale, rtol=1e-12, atol=1e-14
    )
    assert np.all(grad_y[..., [n, 2 * n + 1]] == 0)  # the grippers
    # float32 inputs: gradient in float32, the same numbers to float32 precision
    _, g32 = CostKernel(robot, kind, layout=(columns, scale, bias))(y.astype(np.float32), chol_inv)
    assert g32.dtype == np.float32
    np.testing.assert_allclose(g32, grad_y, rtol=1e-3, atol=1e-3 * np.abs(grad_y).max())


def test_kernel_cost_is_zero_at_its_own_ellipsoid(robot):
    q = _arm_q(robot, 6, seed=5)
    b = robot.bam(q.flatten(-2)).detach() + 1e-6 * torch.eye(3, dtype=torch.float64)
    value, grad = CostKernel(robot, "bam")(q.numpy(), torch.linalg.inv(torch.linalg.cholesky(b)).numpy())
    assert np.abs(value).max() < 1e-20 and np.abs(grad).max() < 1e-8


def test_jacobi_eigensolver_with_repeated_and_spread_eigenvalues():
    for spread, seed in ((0.0, 0), (1e-9, 1), (3.0, 2), (12.0, 3)):
        a = random_spd(8, seed=seed, spread=spread).numpy()
        lam, vec = np.empty(3), np.empty((3, 3))
        for m in a:
            _eigh3(m.copy(), lam, vec)
            np.testing.assert_allclose(vec @ np.diag(lam) @ vec.T, m, rtol=0, atol=1e-13 * np.abs(m).max())
            np.testing.assert_allclose(vec.T @ vec, np.eye(3), atol=1e-14)
            np.testing.assert_allclose(
                np.sort(lam), np.linalg.eigvalsh(m), rtol=1e-12, atol=1e-15 * lam.max()
            )


def test_kernel_checks_shapes(robot):
    kernel = CostKernel(robot, "bam")
    eye = np.eye(3)
    with pytest.raises(ShapeError, match=r"\(\.\.\., 2, 6\) arm joints"):
        kernel(np.zeros((4, 12)), eye)
    with pytest.raises(ShapeError, match=r"chol_inv must be \(\.\.\., 3, 3\)"):
        kernel(np.zeros((4, 2, 6)), np.eye(2))
    with pytest.raises(ShapeError, match="does not broadcast"):
        kernel(np.zeros((4, 2, 6)), np.stack([eye] * 3))
    with pytest.raises(ShapeError, match="layout needs 12"):
        CostKernel(robot, "bam", layout=(np.arange(6), np.ones(6), np.zeros(6)))
    with pytest.raises(ValueError, match="kind must be"):
        CostKernel(robot, "xyz")
