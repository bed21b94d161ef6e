"""Dual-arm robots from robot files: MJCF (through MuJoCo) and URDF (parsed here)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch

from manidp.errors import FileFormatError
from manidp.robot.chain import KinematicChain
from manidp.robot.constructors import register
from manidp.robot.dual_arm import DualArm, JointLimits
from manidp.robot.mujoco_chain import RobotModelError, chain_from_mujoco
from manidp.utils.tensor import as_float64


def stack_chains(left: KinematicChain, right: KinematicChain, where: str) -> KinematicChain:
    if left.n_joints != right.n_joints:
        raise RobotModelError(
            f"{where}: the left arm has {left.n_joints} joints and the right {right.n_joints}; "
            "a DualArm needs arms with the same number of joints"
        )
    return KinematicChain(
        torch.stack([left.fixed, right.fixed]),
        torch.stack([left.axes, right.axes]),
        base=torch.stack([left.base, right.base]),
        tool=torch.stack([left.tool, right.tool]),
    )


def dual_arm_from_model(model: mujoco.MjModel, left: str, right: str, name: str = "mjcf") -> DualArm:
    """DualArm over a compiled MuJoCo model; `left`/`right` are end-effector site names."""
    (cl, il), (cr, ir) = chain_from_mujoco(model, left), chain_from_mujoco(model, right)
    if set(il.joint_ids) & set(ir.joint_ids):
        raise RobotModelError(f"sites {left!r} and {right!r} share joints: they are not on two separate arms")
    chain = stack_chains(cl, cr, "MJCF")
    lower = torch.from_numpy(np.stack([il.range[:, 0], ir.range[:, 0]]))
    upper = torch.from_numpy(np.stack([il.range[:, 1], ir.range[:, 1]]))
    return DualArm(
        name=name,
        chain=chain,
        joint_names=tuple(il.joint_names + ir.joint_names),
        q_offset=torch.from_numpy(np.stack([il.qpos0, ir.qpos0])),
        limits=JointLimits(lower=lower, upper=upper, notes="joint ranges from the MJCF"),
        ee_site_names=(left, right),
        mj_model=model,
    )


@register("mjcf")
def dual_arm_from_mjcf(path: str | Path, left: str, right: str, name: str | None = None) -> DualArm:
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"no MJCF file at {path}")
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:
        raise FileFormatError(f"MuJoCo could not load {path}: {err}") from err
    return dual_arm_from_model(model, left, right, name=name or path.stem)


# ------------------------------------------------------------------------ URDF
def _floats(text: str | None, n: int, default: float = 0.0) -> np.ndarray:
    if text is None:
        return np.full(n, default)
    vals = np.array([float(v) for v in text.split()])
    if vals.shape != (n,):
        raise FileFormatError(f"expected {n} numbers, got {text!r}")
    return vals


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _origin(joint: ET.Element) -> np.ndarray:
    origin = joint.find("origin")
    out = np.eye(4)
    if origin is not None:
        out[:3, :3] = _rpy_matrix(_floats(origin.get("rpy"), 3))
        out[:3, 3] = _floats(origin.get("xyz"), 3)
    return out


def _urdf_chain(root: ET.Element, ee_link: str, where: str) -> tuple[KinematicChain, dict[str, Any]]:
    links = {link.get("name") for link in root.findall("link")}
    if ee_link not in links:
        raise RobotModelError(f"{where} has no link named {ee_link!r}; its links are {sorted(links)}")
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
    path = []
    link = ee_link
    while link in by_child:
        joint = by_child[link]
        path.append(joint)
        link = joint.find("parent").get("link")
    path.reverse()
    fixed, axes, names, lower, upper, velocity, effort = [], [], [], [], [], [], []
    pending = np.eye(4)
    for joint in path:
        kind = joint.get("type")
        pending = pending @ _origin(joint)
        if kind == "fixed":
            continue
        if kind not in ("revolute", "continuous"):
            raise RobotModelError(
                f"joint {joint.get('name')!r} on the path to {ee_link!r} is {kind}; "
                "only revolute joints are supported"
            )
        fixed.append(pending)
        axis = joint.find("axis")  # URDF's default axis is x
        axes.append(_floats(axis.get("xyz"), 3) if axis is not None else np.array([1.0, 0.0, 0.0]))
        pending = np.eye(4)
        names.append(joint.get("name"))
        lim = joint.find("limit")
        continuous = kind == "continuous" or lim is None
        lower.append(-math.inf if continuous else float(lim.get("lower", -math.inf)))
        upper.append(math.inf if continuous else float(lim.get("upper", math.inf)))
        velocity.append(float(lim.get("velocity", 0.0)) if lim is not None else 0.0)
        effort.append(float(lim.get("effort", 0.0)) if lim is not None else 0.0)
    if not fixed:
        raise RobotModelError(f"no revolute joint lies between the root of {where} and link {ee_link!r}")
    chain = KinematicChain(
        torch.from_numpy(np.stack(fixed)),
        torch.from_numpy(np.stack(axes)),
        tool=torch.from_numpy(pending),
        joint_names=names,
    )
    return chain, {"names": names, "lower": lower, "upper": upper, "velocity": velocity, "effort": effort}


@register("urdf")
def dual_arm_from_urdf(
    path: str | Path,
    left: str,
    right: str,
    left_base: Any = None,
    right_base: Any = None,
    name: str | None = None,
) -> DualArm:
    """DualArm from a URDF: `left`/`right` are end-effector link names; the bases place the URDF root
    of each arm in the world (identity by default, for one URDF that holds both arms)."""
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"no URDF file at {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise FileFormatError(f"{path} is not valid XML ({err})") from err
    if root.tag != "robot":
        raise FileFormatError(f"{path} is not a URDF file (root element <{root.tag}>, expected <robot>)")
    (cl, il), (cr, ir) = _urdf_chain(root, left, str(path)), _urdf_chain(root, right, str(path))
    if set(il["names"]) & set(ir["names"]):
        raise RobotModelError(f"links {left!r} and {right!r} share joints: they are not on two separate arms")
    for chain, base in ((cl, left_base), (cr, right_base)):
        if base is not None:
            chain.base = as_float64(base, "base").reshape(4, 4).clone()
    chain = stack_chains(cl, cr, str(path))

    def pair(key: str) -> torch.Tensor:
        return torch.tensor([il[key], ir[key]], dtype=torch.float64)

    velocity, effort = pair("velocity"), pair("effort")
    return DualArm(
        name=name or root.get("name") or path.stem,
        chain=chain,
        joint_names=tuple(il["names"] + ir["names"]),
        limits=JointLimits(
            lower=pair("lower"),
            upper=pair("upper"),
            velocity=velocity if bool((velocity > 0).all()) else None,
            torque=effort if bool((effort > 0).all()) else None,
            notes="limits from the URDF (velocity / torque omitted where the file gives none)",
        ),
    )
