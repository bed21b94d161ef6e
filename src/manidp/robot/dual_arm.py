"""Dual-arm robots: both arms' kinematics in one batched, differentiable model.

Joint vectors use the 14-value layout of the project,
    [left joint 1..n, left gripper, right joint 1..n, right gripper]   (n = 6 for ALOHA, Nova2),
and the 2n arm joints alone are accepted too. Angles in radians, positions in metres, every
quantity in the world frame unless a docstring says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import torch

from manidp.errors import ShapeError
from manidp.robot.chain import KinematicChain
from manidp.robot.constructors import construct
from manidp.robot.ellipsoids import (
    Block,
    bam,
    brm,
    force_ellipsoid,
    grasp_matrix,
    relative_jacobian_from,
)
from manidp.robot.ellipsoids import velocity_ellipsoid as _velocity_ellipsoid
from manidp.utils.tensor import as_float64, check_finite

if TYPE_CHECKING:
    import mujoco

Weights = Any | Literal["speed_limits", "inverse_torque_limits"] | None
"""Joint weights W: per-joint values, the joint speed limits (velocity capacity, m/s), or the
inverse torque limits (J T^-2 J^T: its force ratio (u^T M u)^-1/2 is the force capacity, N)."""
ROBOTS = ("aloha", "nova2_xtrainer")


@dataclass
class JointLimits:
    """Per-joint limits, (2, n) tensors [left, right]; velocity in rad/s, torque in N m.

    `assumed` names the limits that are not from the robot's description but assumed
    (stated in `notes`)."""

    lower: torch.Tensor
    upper: torch.Tensor
    velocity: torch.Tensor | None = None
    torque: torch.Tensor | None = None
    assumed: tuple[str, ...] = ()
    notes: str = ""

    def to_dict(self) -> dict[str, Any]:
        def lst(x: torch.Tensor | None) -> list | None:
            return None if x is None else x.tolist()

        return {
            "lower": lst(self.lower),
            "upper": lst(self.upper),
            "velocity": lst(self.velocity),
            "torque": lst(self.torque),
            "assumed": list(self.assumed),
            "notes": self.notes,
        }


@dataclass
class DualArm:
    """Two serial arms evaluated together.

    Args:
        name: robot name ("aloha", "nova2_xtrainer", or the user's).
        chain: a KinematicChain with chain_shape (2,) — index 0 left, 1 right.
        joint_names: the 2n arm joints, left then right.
        q_offset: (2, n) subtracted from q before the chain (MuJoCo's qpos0); zeros if None.
        limits: joint limits, if known.
        ee_site_names: (left, right) MuJoCo site names, for MuJoCo-based robots.
        mj_model: the `mujoco.MjModel` whose kinematics this is, for MuJoCo-based robots.
        home: a resting posture in the 14-value layout (zeros if None).
    """

    name: str
    chain: KinematicChain
    joint_names: tuple[str, ...]
    q_offset: torch.Tensor | None = None
    limits: JointLimits | None = None
    ee_site_names: tuple[str, str] | None = None
    mj_model: mujoco.MjModel | None = field(default=None, repr=False)
    home: torch.Tensor | None = None

    def __post_init__(self) -> None:
        if self.chain.chain_shape != (2,):
            raise ShapeError(f"a DualArm needs a chain of shape (2,), got {self.chain.chain_shape}")
        n = self.chain.n_joints
        if len(self.joint_names) != 2 * n:
            raise ShapeError(f"expected {2 * n} joint names, got {len(self.joint_names)}")
        self.q_offset = (
            torch.zeros(2, n, dtype=torch.float64) if self.q_offset is None else as_float64(self.q_offset)
        )
        self._has_offset = bool(self.q_offset.abs().max() > 0)
        self._arm_index = torch.tensor([*range(n), *range(n + 1, 2 * n + 1)])
        self.home = (
            torch.zeros(2 * n + 2, dtype=torch.float64) if self.home is None else as_float64(self.home)
        )

    # ---------------------------------------------------------------- joints
    @property
    def n_arm_joints(self) -> int:
        """n, the joints of one arm."""
        return self.chain.n_joints

    def arm_joints(self, q: Any, validate: bool = True) -> torch.Tensor:
        """(..., 2n + 2) in the 14-value layout or (..., 2n) arm joints -> (..., 2, n).
        `validate=False` skips the finiteness check (inner loops on float64 tensors known finite)."""
        q = as_float64(q, "q")
        n = self.n_arm_joints
        if q.ndim < 1 or q.shape[-1] not in (2 * n, 2 * n + 2):
            raise ShapeError(
                f"q must have {2 * n + 2} values [left {n} joints, left gripper, right {n} joints, "
                "right gripper]"
                f" or the {2 * n} arm joints alone, got shape {tuple(q.shape)}"
            )
        if validate:
            check_finite(q, "q")
        if q.shape[-1] == 2 * n + 2:
            q = q.index_select(-1, self._arm_index)
        q = q.reshape(*q.shape[:-1], 2, n)
        return q - self.q_offset if self._has_offset else q

    def _kin(self, q: Any) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """End-effector rotations (..., 2, 3, 3), positions (..., 2, 3), Jacobians (..., 2, 6, n)."""
        return self.chain.kinematics_unchecked(self.arm_joints(q))

    def mujoco_model(self) -> mujoco.MjModel:
        """The MuJoCo model whose kinematics this robot uses (MuJoCo-based robots only)."""
        if self.mj_model is None:
            raise ValueError(f"robot {self.name!r} was not built from a MuJoCo model")
        return self.mj_model

    def _weights(self, w: Weights) -> tuple[Any, Any]:
        n = self.n_arm_joints
        if w is None:
            return None, None
        if isinstance(w, str):
            if w not in ("speed_limits", "inverse_torque_limits"):
                raise ValueError(
                    f"w must be None, 'speed_limits', 'inverse_torque_limits' or joint weights, got {w!r}"
                )
            attr = "velocity" if w == "speed_limits" else "torque"
            if self.limits is None or getattr(self.limits, attr) is None:
                raise ValueError(f"robot {self.name!r} has no joint {attr} limits")
            lim = getattr(self.limits, attr)
            return (lim[0], lim[1]) if attr == "velocity" else (1.0 / lim[0], 1.0 / lim[1])
        w = as_float64(w, "W")
        if w.shape == (n,):
            return w, w
        if w.shape == (2 * n,):
            return w[:n], w[n:]
        if w.shape == (2 * n, 2 * n):
            if bool(w[:n, n:].abs().max() > 0) or bool(w[n:, :n].abs().max() > 0):
                raise ShapeError(
                    "W couples the two arms (non-zero off-diagonal blocks); expected a block-diagonal W"
                )
            return w[:n, :n], w[n:, n:]
        raise ShapeError(
            f"W must be ({n},) for both arms, ({2 * n},) left then right, "
            f"or ({2 * n}, {2 * n}) block-diagonal;"
            f" got {tuple(w.shape)}"
        )

    # ------------------------------------------------------------ kinematics
    def fk(self, q: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """World poses of the left and right end-effectors, each (..., 4, 4)."""
        ee = self.chain.fk(self.arm_joints(q))
        return ee[..., 0, :, :], ee[..., 1, :, :]

    def jacobians(self, q: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """(J_l, J_r), each (..., 6, n): geometric, rows [v; w], world frame, at the end-effectors."""
        jac = self._kin(q)[2]
        return jac[..., 0, :, :], jac[..., 1, :, :]

    def smallest_singular_values(self, q: Any) -> torch.Tensor:
        """(..., 2): each arm's smallest singular value of its 6 x n Jacobian [v; w], [left, right]
        (m/rad and rad/rad mixed, as the IK weighs them). It is 0 at a kinematic singularity; near
        one, an IK solution moves by up to |dx| / sigma when its target moves by |dx|."""
        return torch.stack([torch.linalg.svdvals(j)[..., -1] for j in self.jacobians(q)], -1)

    def velocity_ellipsoid(self, q: Any, w: Weights = None, block: Block = "translational"):
        """Each arm's velocity ellipsoid J W W^T J^T: (M_l, M_r), 3x3 (default) or 6x6."""
        jl, jr = self.jacobians(q)
        wl, wr = self._weights(w)
        rows = slice(0, 3) if block == "translational" else slice(0, 6)
        return _velocity_ellipsoid(jl[..., rows, :], wl), _velocity_ellipsoid(jr[..., rows, :], wr)

    def force_ellipsoid(self, q: Any, w: Weights = None, block: Block = "translational"):
        """Each arm's force ellipsoid (J (W W^T)^-1 J^T)^-1: (M_l, M_r), 3x3 (default) or 6x6."""
        jl, jr = self.jacobians(q)
        wl, wr = self._weights(w)
        rows = slice(0, 3) if block == "translational" else slice(0, 6)
        return force_ellipsoid(jl[..., rows, :], wl), force_ellipsoid(jr[..., rows, :], wr)

    def _diagonal_weights(self, w: Weights) -> torch.Tensor | None:
        """(2, n) per-joint weights when W is diagonal (or None); raises for full matrices."""
        wl, wr = self._weights(w)
        if wl is None:
            return None
        if wl.ndim != 1:
            raise ShapeError("full (n, n) joint weightings are only supported through manidp.manipulability")
        return torch.stack([wl, wr])

    def bam(self, q: Any, w: Weights = None, object_point: Any | None = None, block: Block = "translational"):
        """BAM (..., 3, 3): translational G = [I3 I3] by default, i.e. (M_l + M_r) / 4; with
        `object_point` (..., 3) the full grasp matrix about that world point (block 3x3 or 6x6)."""
        _, pos, jac = self._kin(q)
        if object_point is None and block == "translational" and not _is_full(w):
            jv = jac[..., :3, :]  # (..., 2, 3, n)
            wd = self._diagonal_weights(w)
            if wd is not None:
                jv = jv * wd[:, None, :]
            return 0.25 * (jv @ jv.mT).sum(-3)
        wl, wr = self._weights(w)
        grasp = None if object_point is None else grasp_matrix(pos[..., 0, :], pos[..., 1, :], object_point)
        return bam(jac[..., 0, :, :], jac[..., 1, :, :], wl, wr, grasp=grasp, block=block)

    def relative_jacobian(self, q: Any) -> torch.Tensor:
        """J_rel (..., 6, 2n) of the right end-effector relative to the left, in the left EE frame."""
        rot, pos, jac = self._kin(q)
        return relative_jacobian_from(
            jac[..., 0, :, :], jac[..., 1, :, :], rot[..., 0, :, :], pos[..., 0, :], pos[..., 1, :]
        )

    def brm(self, q: Any, w: Weights = None, block: Block = "translational") -> torch.Tensor:
        """BRM (..., 3, 3) (or 6x6): J_rel W W^T J_rel^T in the left end-effector frame."""
        if block == "translational" and not _is_full(w):
            # translational rows of J_rel: R_2^T [-(v_l - p x w_l), v_r] with p = p_r - p_l (world),
            # so BRM = R_2^T (A_l A_l^T + V_r V_r^T) R_2 without building J_rel
            rot, pos, jac = self._kin(q)
            p = (pos[..., 1, :] - pos[..., 0, :])[..., None, :]  # (..., 1, 3)
            a_l = jac[..., 0, :3, :] - torch.linalg.cross(p, jac[..., 0, 3:, :].mT, dim=-1).mT
            v_r = jac[..., 1, :3, :]
            wd = self._diagonal_weights(w)
            if wd is not None:
                a_l, v_r = a_l * wd[0], v_r * wd[1]
            r2 = rot[..., 0, :, :]
            return r2.mT @ (a_l @ a_l.mT + v_r @ v_r.mT) @ r2
        wl, wr = self._weights(w)
        weights = (
            None if wl is None else torch.block_diag(*(torch.diag(x) if x.ndim == 1 else x for x in (wl, wr)))
        )
        return brm(self.relative_jacobian(q), weights, block=block)

    # ---------------------------------------------------------- constructors
    # The builders live in aloha.py, nova2.py and files.py and register themselves in
    # `manidp.robot.constructors` (imported with `manidp.robot`): no import back from here.
    @classmethod
    def named(cls, name: str) -> DualArm:
        """A built-in robot by name: one of `ROBOTS`."""
        if name not in ROBOTS:
            raise ValueError(f"robot must be one of {ROBOTS}, got {name!r}")
        return construct(name)

    @classmethod
    def aloha(cls) -> DualArm:
        """ALOHA: two ViperX 300s arms from the gym-aloha MJCF, end-effector sites between the fingers."""
        return construct("aloha")

    @classmethod
    def nova2_xtrainer(cls, **kwargs: Any) -> DualArm:
        """DOBOT X-Trainer: two Nova2 arms from the public DH table (see `manidp.robot.nova2`)."""
        return construct("nova2_xtrainer", **kwargs)

    @classmethod
    def from_mjcf(cls, path: str, left: str, right: str, name: str | None = None) -> DualArm:
        """Any MJCF robot: `left` and `right` name the end-effector sites; bases come from the file."""
        return construct("mjcf", path, left, right, name=name)

    @classmethod
    def from_urdf(
        cls,
        path: str,
        left: str,
        right: str,
        left_base: Any = None,
        right_base: Any = None,
        name: str | None = None,
    ) -> DualArm:
        """Any URDF robot: `left`/`right` name the end-effector links; base poses (4x4) are the
        world poses of the URDF root for each arm (identity: one URDF holding both arms)."""
        return construct("urdf", path, left, right, left_base=left_base, right_base=right_base, name=name)


def _is_full(w: Weights) -> bool:
    """True for a full (n, n) weighting matrix given as an array."""
    return w is not None and not isinstance(w, str) and as_float64(w, "W").ndim == 2
