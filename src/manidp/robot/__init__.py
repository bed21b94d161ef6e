"""Kinematic models of arms and dual-arm robots: batched, differentiable FK and geometric Jacobians."""

from manidp.robot.chain import KinematicChain, skew
from manidp.robot.dual_arm import DualArm, JointLimits
from manidp.robot.mujoco_chain import RobotModelError
from manidp.robot.serial_chain import DHChain, DHJoint

# The builder modules register DualArm's constructors (`manidp.robot.constructors`) when imported,
# so importing any part of manidp.robot makes DualArm.named / .aloha / .from_mjcf ... work.
from manidp.robot import aloha, files, nova2  # noqa: F401  isort: skip

__all__ = ["DHChain", "DHJoint", "DualArm", "JointLimits", "KinematicChain", "RobotModelError", "skew"]
