"""ALOHA (two ViperX 300s 6-DoF arms) from the MJCF and meshes shipped by `gym-aloha`.

The model is edited with `mujoco.MjSpec`, never copied: the insertion task's objects and keyframe
are removed and an end-effector site is added to each gripper link, at the midpoint of the two
finger geoms' centres (between the fingers).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np
import torch

from manidp.robot.constructors import register
from manidp.robot.dual_arm import DualArm, JointLimits
from manidp.robot.files import dual_arm_from_model

SIDES = ("left", "right")
ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
EE_SITES = ("left/ee", "right/ee")

# Identified ALOHA actuator torque limits (N m) per arm joint, as used for the benchmark.
TORQUE_LIMITS = (144.0, 144.0, 59.0, 22.0, 35.0, 35.0)
# No velocity limit is published for the ViperX 300s joints; pi rad/s is assumed.
VELOCITY_LIMIT = np.pi
# gym-aloha's start posture per arm (its keyframe), grippers open.
HOME = (0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 1.0) * 2


def assets_dir() -> Path:
    """The `assets/` folder of the installed gym-aloha package."""
    import gym_aloha

    return Path(gym_aloha.__file__).parent / "assets"


def _finger_midpoint(model: mujoco.MjModel, side: str) -> np.ndarray:
    """Midpoint of the two finger geoms' centres, in the gripper link frame, at qpos0."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    grip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"vx300s_{side}/gripper_link")
    centres = []
    for finger in ("left_finger_link", "right_finger_link"):
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"vx300s_{side}/{finger}")
        centres.append(data.geom_xpos[model.body_geomadr[b]])
    mid = np.mean(centres, axis=0)
    rot = data.xmat[grip].reshape(3, 3)
    return rot.T @ (mid - data.xpos[grip])


def aloha_spec() -> mujoco.MjSpec:
    """MjSpec of the two ALOHA arms (no task objects) with end-effector sites `left/ee`, `right/ee`."""
    spec = mujoco.MjSpec.from_file(str(assets_dir() / "bimanual_viperx_insertion.xml"))
    for body in ("peg", "socket"):
        spec.delete(spec.body(body))
    for key in list(spec.keys):
        spec.delete(key)
    plain = spec.compile()
    for side, site in zip(SIDES, EE_SITES, strict=True):
        spec.body(f"vx300s_{side}/gripper_link").add_site(
            name=site, pos=_finger_midpoint(plain, side), size=[0.005, 0, 0]
        )
    return spec


@lru_cache(maxsize=1)
def _aloha_model() -> mujoco.MjModel:
    return aloha_spec().compile()


@register("aloha")
def build_aloha() -> DualArm:
    model = _aloha_model()
    arm = dual_arm_from_model(model, *EE_SITES, name="aloha")
    torque = torch.tensor([TORQUE_LIMITS, TORQUE_LIMITS], dtype=torch.float64)
    arm.limits = JointLimits(
        lower=arm.limits.lower,
        upper=arm.limits.upper,
        velocity=torch.full((2, 6), VELOCITY_LIMIT, dtype=torch.float64),
        torque=torque,
        assumed=("velocity",),
        notes="joint ranges from the gym-aloha MJCF; torques from an identified ALOHA model "
        "(shoulder 144, elbow 59, forearm roll 22, others 35 N m); velocity pi rad/s assumed",
    )
    arm.home = torch.tensor(HOME, dtype=torch.float64)
    return arm
