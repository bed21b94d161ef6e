"""Serial chains of revolute joints in torch: batched, differentiable FK and geometric Jacobians.

A chain with n joints is the product
    T(q) = base · F_1 · R(a_1, q_1) · F_2 · R(a_2, q_2) · ... · F_n · R(a_n, q_n) · tool
of fixed transforms F_i (4x4) and rotations R(a, q) by q about the unit axis a through the
origin of the frame they follow. Positions in metres, angles in radians, all in float64.
Leading dimensions of `fixed`, `axes`, `base` and `tool` are "chain" dimensions, so that
both arms of a dual-arm robot can be evaluated in one call: q (..., *chains, n).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from manidp.errors import ShapeError
from manidp.utils.tensor import as_float64, check_finite


def skew(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) with skew(v) @ w == cross(v, w)."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack(
        [torch.stack([zero, -z, y], -1), torch.stack([z, zero, -x], -1), torch.stack([-y, x, zero], -1)], -2
    )


class KinematicChain:
    """Revolute serial chain(s): `fk(q)` and `jacobian(q)`.

    Args:
        fixed: (*chains, n, 4, 4) fixed transforms F_i.
        axes: (*chains, n, 3) joint axes a_i in the frame after F_i (normalised here).
        base: (*chains, 4, 4) world pose of the chain's root (identity if None).
        tool: (*chains, 4, 4) end-effector point in the last joint's frame (identity if None).
        joint_names: optional names of the n joints.
    """

    def __init__(
        self,
        fixed: torch.Tensor,
        axes: torch.Tensor,
        base: torch.Tensor | None = None,
        tool: torch.Tensor | None = None,
        joint_names: Sequence[str] | None = None,
    ) -> None:
        fixed, axes = as_float64(fixed, "fixed"), as_float64(axes, "axes")
        if fixed.ndim < 3 or fixed.shape[-2:] != (4, 4):
            raise ShapeError(f"fixed must be (..., n, 4, 4), got {tuple(fixed.shape)}")
        want = (*fixed.shape[:-2], 3)
        if tuple(axes.shape) != want:
            raise ShapeError(f"axes must be {want} to match fixed, got {tuple(axes.shape)}")
        chains = fixed.shape[:-3]
        self.fixed = fixed
        self.axes = axes / torch.linalg.norm(axes, dim=-1, keepdim=True)
        self.joint_names = tuple(joint_names) if joint_names is not None else None
        self._base = self._pose(base, "base", chains)
        self._tool = self._pose(tool, "tool", chains)
        self._prepare()

    @staticmethod
    def _pose(pose: object | None, name: str, chains: tuple[int, ...]) -> torch.Tensor:
        if pose is None:
            return torch.eye(4, dtype=torch.float64).expand(*chains, 4, 4).clone()
        return as_float64(pose, name).expand(*chains, 4, 4).clone()

    @property
    def base(self) -> torch.Tensor:
        """(*chains, 4, 4) world pose of each chain's root."""
        return self._base

    @base.setter
    def base(self, pose: object) -> None:
        self._base = self._pose(pose, "base", self.chain_shape)
        self._prepare()

    @property
    def tool(self) -> torch.Tensor:
        """(*chains, 4, 4) end-effector point in the last joint's frame."""
        return self._tool

    @tool.setter
    def tool(self, pose: object) -> None:
        self._tool = self._pose(pose, "tool", self.chain_shape)
        self._prepare()

    def _prepare(self) -> None:
        """Constants of the forward pass. By Rodrigues (K_i = skew(a_i) as a 4x4), joint i's local
        transform F_i [R(a_i, q) 0; 0 1] = F_i + sin(q) F_i K_i + (1 - cos q) F_i K_i^2 is
        C_i + sin(q) S_i + cos(q) K'_i with constant 4x4s, the base pose folded into joint 1's."""
        n = self.n_joints
        k = torch.zeros(*self.axes.shape[:-1], 4, 4, dtype=torch.float64)
        k[..., :3, :3] = skew(self.axes)
        fk1 = self.fixed @ k
        fk2 = fk1 @ k
        const = self.fixed + fk2  # (*chains, n, 4, 4)
        coef = torch.stack([fk1, -fk2], -3)  # (*chains, n, 2, 4, 4)
        const[..., 0, :, :] = self._base @ const[..., 0, :, :]
        coef[..., 0, :, :, :] = self._base[..., None, :, :] @ coef[..., 0, :, :, :]
        self._local_const = const.reshape(*self.chain_shape, n, 16)
        self._local_sin, self._local_cos = coef.reshape(*self.chain_shape, n, 2, 16).unbind(-2)
        self._axis_columns = self.axes[..., None]  # (*chains, n, 3, 1)
        self._single: dict[int, tuple[torch.Tensor, ...]] = {}  # single_chain_columns' constants

    def rodrigues_constants(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(C (*chains, n, 16), S (*chains, n, 2, 16)) with joint i's local transform, flattened
        row-major, C_i + sin(q_i) S_i0 + cos(q_i) S_i1, the base pose folded into joint 1's: the
        product of the n local transforms is the world pose of the last joint's frame."""
        return self._local_const, torch.stack([self._local_sin, self._local_cos], -2)

    @property
    def n_joints(self) -> int:
        return self.fixed.shape[-3]

    @property
    def chain_shape(self) -> tuple[int, ...]:
        return tuple(self.fixed.shape[:-3])

    def check_q(self, q: object, name: str = "q") -> torch.Tensor:
        q = as_float64(q, name)
        want = (*self.chain_shape, self.n_joints)
        if q.ndim < len(want) or tuple(q.shape[q.ndim - len(want) :]) != want:
            raise ShapeError(
                f"{name} must have shape (..., {', '.join(map(str, want))}), got {tuple(q.shape)}"
            )
        check_finite(q, name)
        return q

    def joint_frames(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """World frames after each joint (..., n, 4, 4) and the end-effector pose (..., 4, 4)."""
        return self._frames(self.check_q(q))

    def _frames(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n, batch = self.n_joints, q.shape[:-1]
        s, c = torch.sin(q)[..., None], torch.cos(q)[..., None]
        local = torch.addcmul(torch.addcmul(self._local_const, s, self._local_sin), c, self._local_cos)
        # flat batches and plain bmm: the products are tiny, so dispatch overhead is what counts
        joints = local.reshape(-1, n, 4, 4).unbind(1)
        pose, frames = joints[0], [joints[0]]
        for local_i in joints[1:]:
            pose = torch.bmm(pose, local_i)
            frames.append(pose)
        ee = torch.matmul(pose.reshape(*batch, 4, 4), self._tool)
        return torch.stack(frames, -3).reshape(*batch, n, 4, 4), ee

    def kinematics(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """End-effector rotation (..., 3, 3), position (..., 3) and geometric Jacobian (..., 6, n).

        Differentiable in q with a closed-form backward (the derivative of the geometric
        Jacobian, `jacobian_derivative`), which is several times cheaper than autograd through
        the chain of matrix products.
        """
        return _ChainKinematics.apply(self.check_q(q), self)

    def kinematics_unchecked(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """`kinematics` for a q already known to be a finite float64 tensor of the right shape."""
        return _ChainKinematics.apply(q, self)

    def fk(self, q: torch.Tensor) -> torch.Tensor:
        """End-effector pose in the world frame: (..., n) -> (..., 4, 4)."""
        rot, pos, _ = self.kinematics(q)
        top = torch.cat([rot, pos[..., None]], -1)
        bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64).expand(*pos.shape[:-1], 1, 4)
        return torch.cat([top, bottom], -2)

    def jacobian(self, q: torch.Tensor) -> torch.Tensor:
        """Geometric Jacobian, world frame, rows [v; w], point at the end-effector: (..., 6, n)."""
        return self.kinematics(q)[2]

    def jacobian_derivative(self, q: torch.Tensor) -> torch.Tensor:
        """dJ/dq (..., 6, n, n) with [..., :, i, j] = d(column i)/d(q_j), in closed form:
        [w_j x v_i ; w_j x w_i] for j < i and [w_i x v_j ; 0] for j >= i (v, w: columns of J)."""
        jac = self.jacobian(q).detach()
        v, w = jac[..., :3, :].mT, jac[..., 3:, :].mT  # (..., n, 3)
        n = self.n_joints
        before = torch.tril(torch.ones(n, n, dtype=torch.bool), diagonal=-1)[..., None]  # [i, j]: j < i
        dv = torch.where(
            before,
            torch.linalg.cross(w[..., None, :, :], v[..., :, None, :], dim=-1),
            torch.linalg.cross(w[..., :, None, :], v[..., None, :, :], dim=-1),
        )
        dw = torch.where(before, torch.linalg.cross(w[..., None, :, :], w[..., :, None, :], dim=-1), 0.0)
        return torch.cat([dv, dw], -1).movedim(-1, -3)


def _axial(m: torch.Tensor) -> torch.Tensor:
    """a with <m, skew(z)> = z . a for every z: (..., 3, 3) -> (..., 3)."""
    return torch.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1
    )


def chain_columns(
    chain: KinematicChain, q: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Without autograd: joint axes z (..., n, 3), linear Jacobian columns v (..., n, 3), and the
    end-effector rotation (..., 3, 3) and position (..., 3), for a checked q (..., n)."""
    with torch.no_grad():
        frames, ee = chain._frames(q)
        z = torch.matmul(frames[..., :3, :3], chain._axis_columns).squeeze(-1)  # R_i a_i
        v = torch.linalg.cross(z, ee[..., None, :3, 3] - frames[..., :3, 3], dim=-1)
    return z, v, ee[..., :3, :3], ee[..., :3, 3]


def single_chain_columns(
    chain: KinematicChain, index: int, q: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """`chain_columns` of one chain `index` (of a chain_shape (k,) chain) alone, for a checked
    q (..., n) of that chain: z, v (..., n, 3), rotation (..., 3, 3), position (..., 3), without
    autograd. The same operations on the same values as `chain_columns`, so the numbers are
    the same to the bit; for inner loops (IK) that need one arm and no gradient."""
    n, batch = chain.n_joints, q.shape[:-1]
    consts = chain._single.get(index)
    if consts is None:  # chain `index`'s slices of the constants, contiguous
        parts = (chain._local_const, chain._local_sin, chain._local_cos, chain._tool, chain._axis_columns)
        consts = tuple(t[index].contiguous() for t in parts)
        chain._single[index] = consts
    const, sin, cos, tool, axes = consts
    with torch.no_grad():
        s, c = torch.sin(q).unsqueeze(-1), torch.cos(q).unsqueeze(-1)
        local = torch.addcmul(torch.addcmul(const, s, sin), c, cos)
        joints = local.view(-1, n, 4, 4).unbind(1)
        pose, frames = joints[0], [joints[0]]
        for local_i in joints[1:]:
            pose = torch.bmm(pose, local_i)
            frames.append(pose)
        flat = pose.shape[0]
        # explicit bmm (not matmul, which may hand a 2-D operand to BLAS): as in chain_columns
        ee = torch.bmm(pose, tool.expand(flat, 4, 4)).view(*batch, 4, 4)
        stacked = torch.stack(frames, 1)  # (flat, n, 4, 4)
        z = torch.bmm(stacked[..., :3, :3].reshape(-1, 3, 3), axes.expand(flat, n, 3, 1).reshape(-1, 3, 1))
        z = z.view(*batch, n, 3)
        v = torch.linalg.cross(z, ee[..., None, :3, 3] - stacked[..., :3, 3].view(*batch, n, 3), dim=-1)
    return z, v, ee[..., :3, :3], ee[..., :3, 3]


def chain_vjp(
    z: torch.Tensor,
    v: torch.Tensor,
    rot: torch.Tensor,
    g_rot: torch.Tensor | None = None,
    g_pos: torch.Tensor | None = None,
    g_v: torch.Tensor | None = None,
    g_z: torch.Tensor | None = None,
) -> torch.Tensor:
    """Gradient in q (..., n) of a scalar whose gradients in the end-effector rotation (..., 3, 3),
    position (..., 3) and Jacobian columns v, z (..., n, 3) are given (None = zero).

    With v_i, z_i the columns of J (linear, angular):
        dp/dq_j = v_j,   dR/dq_j = skew(z_j) R,
        dv_i/dq_j = z_j x v_i (j <= i),  z_i x v_j (j > i),   dz_i/dq_j = z_j x z_i (j < i), 0 else,
    so that the contraction needs only cumulative sums over the joints.
    """
    grad = torch.zeros(z.shape[:-1], dtype=z.dtype)
    if g_pos is not None:
        grad = grad + (g_pos[..., None, :] * v).sum(-1)
    if g_rot is not None:
        grad = grad + (z * _axial(g_rot @ rot.mT)[..., None, :]).sum(-1)
    if g_v is not None or g_z is not None:
        gv = torch.zeros_like(v) if g_v is None else g_v
        # grad_j = z_j . sum_{i >= j} (v_i x gv_i) + z_j . sum_{i > j} (z_i x gz_i)
        #        + v_j . sum_{i < j} (gv_i x z_i)
        c = torch.linalg.cross(v, gv, dim=-1)
        ce = c if g_z is None else c + torch.linalg.cross(z, g_z, dim=-1)
        d = torch.linalg.cross(gv, z, dim=-1)
        suffix = ce.sum(-2, keepdim=True) - torch.cumsum(ce, -2) + c  # inclusive for c, exclusive for e
        prefix = torch.cumsum(d, -2) - d
        grad = grad + (z * suffix + v * prefix).sum(-1)
    return grad


class _ChainKinematics(torch.autograd.Function):
    """q (..., n) -> (R_ee, p_ee, J) with the closed-form backward of `chain_vjp`."""

    @staticmethod
    def forward(ctx, q: torch.Tensor, chain: KinematicChain):  # type: ignore[override]
        z, v, rot, pos = chain_columns(chain, q)
        rot, pos = rot.contiguous(), pos.contiguous()
        ctx.save_for_backward(z, v, rot)
        return rot, pos, torch.cat([v, z], -1).mT

    @staticmethod
    def backward(ctx, g_rot: torch.Tensor | None, g_pos: torch.Tensor | None, g_jac: torch.Tensor | None):  # type: ignore[override]
        z, v, rot = ctx.saved_tensors
        g_v = g_z = None
        if g_jac is not None:
            g_v, g_z = g_jac[..., :3, :].mT, g_jac[..., 3:, :].mT
        return chain_vjp(z, v, rot, g_rot, g_pos, g_v, g_z), None
