"""DOBOT X-Trainer: two DOBOT Nova2 6-DoF arms from the public DH table.

DH (theta, d, a, alpha), metres and radians:
    (q1, 0.2234, 0, pi/2), (q2 - pi/2, 0, -0.280, 0), (q3, 0, -0.225, 0),
    (q4 - pi/2, 0.1175, 0, pi/2), (q5, 0.120, 0, -pi/2), (q6, 0.088, 0, 0)
with the tool point 0.2 m along the last z axis. At q = 0 this matches the official
`nova2_robot.urdf` (Dobot-Arm/DOBOT_6Axis_ROS2_V3 and _V4, dobot_rviz/urdf) to 0.02 mm, with the
same joint axis signs; the joint ranges below are that URDF's. The URDF gives no velocity or
torque limits (zeros), so the ones here are assumed and labelled so.
"""

from __future__ import annotations

import math

import torch

from manidp.robot.constructors import register
from manidp.robot.dual_arm import DualArm, JointLimits
from manidp.robot.files import stack_chains
from manidp.robot.serial_chain import DHChain, DHJoint

NOVA2_DH = (
    DHJoint(d=0.2234, a=0.0, alpha=math.pi / 2),
    DHJoint(d=0.0, a=-0.280, alpha=0.0, theta_offset=-math.pi / 2),
    DHJoint(d=0.0, a=-0.225, alpha=0.0),
    DHJoint(d=0.1175, a=0.0, alpha=math.pi / 2, theta_offset=-math.pi / 2),
    DHJoint(d=0.120, a=0.0, alpha=-math.pi / 2),
    DHJoint(d=0.088, a=0.0, alpha=0.0),
)
TOOL_OFFSET = 0.2
URDF_LIMITS = ((-6.28, 6.28), (-3.14, 3.14), (-2.79, 2.79), (-6.28, 6.28), (-6.28, 6.28), (-6.28, 6.28))
ASSUMED_VELOCITY = math.pi  # rad/s, all joints
ASSUMED_TORQUE = (60.0, 60.0, 30.0, 10.0, 10.0, 10.0)  # N m
# a bent, forward-reaching posture per arm, gripper open
HOME = (0.0, -0.6, 1.6, -1.0, -1.5708, 0.0, 1.0) * 2


def base_pose(x: float, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> torch.Tensor:
    """4x4 world pose at (x, y, z), rotated by `yaw` about z."""
    pose = torch.eye(4, dtype=torch.float64)
    c, s = math.cos(yaw), math.sin(yaw)
    pose[:2, :2] = torch.tensor([[c, -s], [s, c]], dtype=torch.float64)
    pose[:3, 3] = torch.tensor([x, y, z], dtype=torch.float64)
    return pose


@register("nova2_xtrainer")
def build_nova2_xtrainer(
    separation: float = 1.08,
    left_base: torch.Tensor | None = None,
    right_base: torch.Tensor | None = None,
    tool_offset: float = TOOL_OFFSET,
) -> DualArm:
    """Two Nova2 arms. By default the bases stand `separation` m apart along x, centred on the
    world origin, the right base rotated by pi about z (one public X-Trainer setup); pass
    `left_base` / `right_base` (4x4 world poses) for your own placement."""
    tool = torch.eye(4, dtype=torch.float64)
    tool[2, 3] = tool_offset
    lb = base_pose(-separation / 2) if left_base is None else left_base
    rb = base_pose(separation / 2, yaw=math.pi) if right_base is None else right_base
    names = [f"joint{i}" for i in range(1, 7)]
    left = DHChain(NOVA2_DH, base=lb, tool=tool, joint_names=names)
    right = DHChain(NOVA2_DH, base=rb, tool=tool, joint_names=names)
    lim = torch.tensor(URDF_LIMITS, dtype=torch.float64).T  # (2, 6): lower, upper
    return DualArm(
        name="nova2_xtrainer",
        chain=stack_chains(left, right, "nova2_xtrainer"),
        joint_names=tuple([f"left/{n}" for n in names] + [f"right/{n}" for n in names]),
        limits=JointLimits(
            lower=lim[0].expand(2, 6).clone(),
            upper=lim[1].expand(2, 6).clone(),
            velocity=torch.full((2, 6), ASSUMED_VELOCITY, dtype=torch.float64),
            torque=torch.tensor([ASSUMED_TORQUE, ASSUMED_TORQUE], dtype=torch.float64),
            assumed=("velocity", "torque"),
            notes="joint ranges from the official nova2_robot.urdf; velocity (pi rad/s) and torque "
            "(60, 60, 30, 10, 10, 10 N m) limits are assumed: Dobot publishes none",
        ),
        home=torch.tensor(HOME, dtype=torch.float64),
    )
