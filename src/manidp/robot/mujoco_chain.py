"""Kinematic chains read from a compiled MuJoCo model (`mujoco.MjModel`).

The chain runs from the world body to a site; every hinge joint on that path is a chain joint
(in path order). Slide, ball and free joints on the path are refused: the Jacobian of such a
chain would not be the arm's. Hinge angles are measured from `qpos0` as in MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from manidp.errors import ManidpError
from manidp.robot.chain import KinematicChain


class RobotModelError(ManidpError, ValueError):
    """A robot description lacks a named frame or has joints the kinematics cannot handle."""


def pose_matrix(pos: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a position and a MuJoCo (w, x, y, z) quaternion."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(quat_wxyz, dtype=np.float64))
    out = np.eye(4)
    out[:3, :3] = rot.reshape(3, 3)
    out[:3, 3] = pos
    return out


def translation(p: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = p
    return out


@dataclass
class MujocoChainInfo:
    """What was read besides the kinematics: MuJoCo ids and the joints' limits."""

    joint_ids: list[int]
    joint_names: list[str]
    qpos_adr: list[int]
    dof_adr: list[int]
    qpos0: np.ndarray
    range: np.ndarray  # (n, 2) radians, +-inf where unlimited
    site_id: int


def site_id(model: mujoco.MjModel, name: str) -> int:
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
    if sid < 0:
        sites = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(model.nsite)]
        raise RobotModelError(f"the MuJoCo model has no site named {name!r}; its sites are {sites}")
    return sid


def chain_from_mujoco(model: mujoco.MjModel, site: str) -> tuple[KinematicChain, MujocoChainInfo]:
    """The hinge chain from the world to `site`, with the site as the end-effector point."""
    sid = site_id(model, site)
    bodies = []
    b = int(model.site_bodyid[sid])
    while b != 0:
        bodies.append(b)
        b = int(model.body_parentid[b])
    bodies.reverse()

    fixed, axes, ids = [], [], []
    pending = np.eye(4)  # fixed transform accumulated since the last joint
    for body in bodies:
        pending = pending @ pose_matrix(model.body_pos[body], model.body_quat[body])
        for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                kind = mujoco.mjtJoint(model.jnt_type[j]).name
                raise RobotModelError(
                    f"joint {name!r} on the path to site {site!r} is {kind}; only hinges are supported"
                )
            anchor = model.jnt_pos[j]
            fixed.append(pending @ translation(anchor))
            axes.append(model.jnt_axis[j].copy())
            ids.append(j)
            pending = translation(-anchor)
    if not ids:
        raise RobotModelError(f"no hinge joint lies between the world and site {site!r}")
    tool = pending @ pose_matrix(model.site_pos[sid], model.site_quat[sid])
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ids]
    qpos_adr = [int(model.jnt_qposadr[j]) for j in ids]
    limited = model.jnt_limited[ids].astype(bool)
    rng = np.where(limited[:, None], model.jnt_range[ids], np.array([-np.inf, np.inf]))
    info = MujocoChainInfo(
        joint_ids=ids,
        joint_names=names,
        qpos_adr=qpos_adr,
        dof_adr=[int(model.jnt_dofadr[j]) for j in ids],
        qpos0=model.qpos0[qpos_adr].copy(),
        range=rng,
        site_id=sid,
    )
    chain = KinematicChain(
        torch.from_numpy(np.stack(fixed)),
        torch.from_numpy(np.stack(axes)),
        tool=torch.from_numpy(tool),
        joint_names=names,
    )
    return chain, info
