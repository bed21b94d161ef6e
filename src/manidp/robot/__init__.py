"""Kinematic models of arms: batched, differentiable forward kinematics and geometric Jacobians."""

from manidp.robot.serial_chain import DHChain, DHJoint

__all__ = ["DHChain", "DHJoint"]
