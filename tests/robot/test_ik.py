"""The IK's one-arm fast path gives the numbers of the two-arm kinematics to the bit."""

import pytest
import torch

from manidp.robot import DualArm
from manidp.robot.chain import chain_columns, single_chain_columns
from manidp.robot.ik import solve_ik


@pytest.fixture(scope="module", params=["aloha", "nova2_xtrainer"])
def arm(request) -> DualArm:
    return getattr(DualArm, request.param)()


@pytest.mark.parametrize("batch", [(), (5,), (2, 3)])
def test_one_chain_alone_gives_the_bits_of_both_chains(arm, batch):
    q = torch.randn(
        *batch, 2, arm.n_arm_joints, dtype=torch.float64, generator=torch.Generator().manual_seed(0)
    )
    both = chain_columns(arm.chain, q)
    for side in (0, 1):
        alone = single_chain_columns(arm.chain, side, q[..., side, :])
        for a, b in zip(alone, both, strict=True):
            assert torch.equal(a, b.select(len(batch), side))  # the chain dimension follows the batch


@pytest.mark.parametrize("side", [0, 1])
@pytest.mark.parametrize("with_rotation", [True, False])
@pytest.mark.parametrize("batch", [(), (4,)])
def test_ik_without_autograd_gives_the_bits_of_the_differentiable_iteration(arm, side, with_rotation, batch):
    """The differentiable iteration (taken when an input requires grad) against the fast one."""
    gen = torch.Generator().manual_seed(1)
    n = arm.n_arm_joints
    start = 0.3 * torch.randn(*batch, n, dtype=torch.float64, generator=gen)
    full = torch.zeros(*batch, 2 * n, dtype=torch.float64)
    full[..., side * n : (side + 1) * n] = start + 0.2
    rot, pos, _ = arm._kin(full)
    rot, pos = rot[..., side, :, :], pos[..., side, :]
    rotation = rot if with_rotation else None
    fast = solve_ik(arm, side, pos, rotation, start, iterations=40)
    slow = solve_ik(arm, side, pos.clone().requires_grad_(), rotation, start, iterations=40)
    assert torch.equal(fast[0], slow[0].detach()) and torch.equal(fast[1], slow[1].detach())
