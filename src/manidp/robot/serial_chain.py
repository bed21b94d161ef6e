"""Serial arms from standard Denavit-Hartenberg tables.

Link transform i (standard DH): A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i), with
theta_i = q_i + theta_offset_i. Positions in metres, angles in radians.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from manidp.robot.chain import KinematicChain
from manidp.utils.tensor import as_float64


@dataclass(frozen=True)
class DHJoint:
    """One revolute joint of a standard DH table (metres, radians)."""

    d: float
    a: float
    alpha: float
    theta_offset: float = 0.0


def dh_fixed_transform(joint: DHJoint) -> torch.Tensor:
    """Rz(theta_offset) Tz(d) Tx(a) Rx(alpha): the part of A_i that follows the joint rotation."""
    ct, st = math.cos(joint.theta_offset), math.sin(joint.theta_offset)
    ca, sa = math.cos(joint.alpha), math.sin(joint.alpha)
    return torch.tensor(
        [
            [ct, -st * ca, st * sa, joint.a * ct],
            [st, ct * ca, -ct * sa, joint.a * st],
            [0.0, sa, ca, joint.d],
            [0.0, 0.0, 0.0, 1.0],
        ],
        dtype=torch.float64,
    )


class DHChain(KinematicChain):
    """A revolute arm from a standard DH table; `fk(q)` and `jacobian(q)` over q (..., n).

    Args:
        joints: the DH rows, base to tip.
        base: (4, 4) world pose of the DH base frame (identity if None).
        tool: (4, 4) end-effector point in the last DH frame (identity if None).
    """

    def __init__(
        self,
        joints: Sequence[DHJoint],
        base: torch.Tensor | None = None,
        tool: torch.Tensor | None = None,
        joint_names: Sequence[str] | None = None,
    ) -> None:
        if len(joints) == 0:
            raise ValueError("a DHChain needs at least one joint")
        self.dh = tuple(joints)
        after = [dh_fixed_transform(j) for j in joints]
        # joint i rotates about z of frame i-1, so F_1 = I and F_{i+1} = the fixed part of A_i
        fixed = torch.stack([torch.eye(4, dtype=torch.float64), *after[:-1]])
        tool_t = after[-1] if tool is None else after[-1] @ as_float64(tool, "tool")
        axes = torch.tensor([[0.0, 0.0, 1.0]] * len(joints), dtype=torch.float64)
        super().__init__(fixed, axes, base=base, tool=tool_t, joint_names=joint_names)
