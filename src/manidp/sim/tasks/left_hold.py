"""What the tasks whose object is held rigidly by the left gripper share."""

from __future__ import annotations

import numpy as np
import torch

from manidp.robot import DualArm
from manidp.sim.ik import place_hand
from manidp.sim.scene import ARM_KP, PAD_RADIUS

HOLD_AT = np.array([-0.17, 0.5, 0.30])  # m, world: the left pad centre when holding (before jitter)


class HeldByLeftHand:
    """Start posture with the left hand at HOLD_AT (jittered per episode, level gripper) and the
    expert's left setpoint that holds still against a known load."""

    def initial_arm_qpos(self, arm: DualArm, rng: np.random.Generator) -> np.ndarray:
        home = arm.home.numpy()
        hold_at = HOLD_AT + np.array([0.0, rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02)])
        left = place_hand(arm, 0, hold_at, 0.0, torch.from_numpy(home[:6]), PAD_RADIUS)
        return np.concatenate([left.numpy(), home[7:13]])

    @staticmethod
    def left_hold_setpoint(arm: DualArm, qpos: np.ndarray, reaction: np.ndarray) -> np.ndarray:
        """Left servo setpoint (6,) that keeps the left pad where it is in `qpos` (14,) while its
        servos push with the wrench `reaction` (6,) against the load the right hand will apply."""
        pose = arm.fk(torch.from_numpy(qpos))[0].numpy()
        pad = pose[:3, 3] + PAD_RADIUS * pose[:3, 0]
        return place_hand(arm, 0, pad, 0.0, torch.from_numpy(qpos[:6]), PAD_RADIUS, reaction, ARM_KP).numpy()
