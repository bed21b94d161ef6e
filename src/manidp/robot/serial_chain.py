"""Serial arms from standard Denavit-Hartenberg tables, in torch (batched, differentiable).

Link transform i (standard DH): A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i), with
theta_i = q_i + theta_offset_i for revolute joints. Positions in metres, angles in radians.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from manidp.errors import ShapeError
from manidp.utils.tensor import as_float64, check_finite


@dataclass(frozen=True)
class DHJoint:
    """One revolute joint of a standard DH table (metres, radians)."""

    d: float
    a: float
    alpha: float
    theta_offset: float = 0.0


def _dh_transform(theta: torch.Tensor, d: float, a: float, alpha: float) -> torch.Tensor:
    """(...,) joint angles -> (..., 4, 4) homogeneous link transforms."""
    ct, st = torch.cos(theta), torch.sin(theta)
    ca, sa = (
        torch.cos(torch.tensor(alpha, dtype=theta.dtype)),
        torch.sin(torch.tensor(alpha, dtype=theta.dtype)),
    )
    zero, one = torch.zeros_like(theta), torch.ones_like(theta)
    rows = [
        torch.stack([ct, -st * ca, st * sa, a * ct], -1),
        torch.stack([st, ct * ca, -ct * sa, a * st], -1),
        torch.stack([zero, sa * one, ca * one, d * one], -1),
        torch.stack([zero, zero, zero, one], -1),
    ]
    return torch.stack(rows, -2)


class DHChain:
    """A revolute serial arm: `fk(q)` and `jacobian(q)` over q (..., n) in float64.

    Args:
        joints: the DH rows, base to tip.
        base: (4, 4) pose of the DH base frame in the world frame (default identity).
        tool: (4, 4) pose of the end-effector point in the last DH frame (default identity).
    """

    def __init__(
        self, joints: Sequence[DHJoint], base: torch.Tensor | None = None, tool: torch.Tensor | None = None
    ):
        if len(joints) == 0:
            raise ValueError("a DHChain needs at least one joint")
        self.joints = tuple(joints)
        eye = torch.eye(4, dtype=torch.float64)
        self.base = eye.clone() if base is None else as_float64(base, "base")
        self.tool = eye.clone() if tool is None else as_float64(tool, "tool")
        for name, pose in (("base", self.base), ("tool", self.tool)):
            if pose.shape != (4, 4):
                raise ShapeError(
                    f"{name} must be a (4, 4) homogeneous transform, got shape {tuple(pose.shape)}"
                )

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    def _check_q(self, q: torch.Tensor) -> torch.Tensor:
        q = as_float64(q, "q")
        if q.ndim < 1 or q.shape[-1] != self.n_joints:
            raise ShapeError(f"q must have shape (..., {self.n_joints}), got {tuple(q.shape)}")
        check_finite(q, "q")
        return q

    def frames(self, q: torch.Tensor) -> torch.Tensor:
        """World poses of the DH frames 0..n and the tool: (..., n + 2, 4, 4)."""
        q = self._check_q(q)
        pose = self.base.expand(*q.shape[:-1], 4, 4)
        out = [pose]
        for i, j in enumerate(self.joints):
            pose = pose @ _dh_transform(q[..., i] + j.theta_offset, j.d, j.a, j.alpha)
            out.append(pose)
        out.append(pose @ self.tool)
        return torch.stack(out, -3)

    def fk(self, q: torch.Tensor) -> torch.Tensor:
        """World pose of the end-effector: (..., n) -> (..., 4, 4)."""
        return self.frames(q)[..., -1, :, :]

    def jacobian(self, q: torch.Tensor) -> torch.Tensor:
        """Geometric Jacobian, world frame, rows [v; w], point at the end-effector: (..., 6, n)."""
        frames = self.frames(q)
        z = frames[..., :-2, :3, 2]  # joint axes: z of frames 0..n-1, (..., n, 3)
        p = frames[..., :-2, :3, 3]
        p_ee = frames[..., -1, :3, 3].unsqueeze(-2)
        jv = torch.linalg.cross(z, p_ee - p, dim=-1)
        return torch.cat([jv, z], dim=-1).mT
