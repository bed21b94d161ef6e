"""Kinematic models of arms and dual-arm robots: batched, differentiable FK and geometric Jacobians."""

from manidp.robot.chain import KinematicChain, skew
from manidp.robot.dual_arm import DualArm, JointLimits
from manidp.robot.mujoco_chain import RobotModelError
from manidp.robot.serial_chain import DHChain, DHJoint

__all__ = ["DHChain", "DHJoint", "DualArm", "JointLimits", "KinematicChain", "RobotModelError", "skew"]
