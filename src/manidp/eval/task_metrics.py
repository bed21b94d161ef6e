"""Per-episode task-compatibility figures beside the capped capacity TCI, and what Fig. 6 needs.

The environment's TCI (`capacity_tci`, averaged over all steps) is capped at 1 and saturates once a
posture covers the demands; these figures are computed over the steps where the task pushes:

- push steps: the steps at which some arm joint works at `push_effort` or more of its limit (the
  task's `limit`: |actuator torque| / torque limit, or |joint speed| / speed limit), read from the
  simulator at the observation before each action. Measured on the experts' box lifting and plate
  wiping demonstrations: 0.02-0.09 in free motion (gravity), 0.24-0.81 while squeezing, lifting or
  pressing, so the default 0.25 keeps the pushing phase. A policy that never pushes has none.
- capacity_margin: mean over the push steps of min_k rho_k / d_k, the weakest task direction's
  guaranteed capacity (N or m/s, `transmission_ratios` under the joint limits) over the task's
  demand there, uncapped (`manidp.manipulability.capacity_margin`); capacity_margin_min: its minimum
  over the push steps. Null without push steps.
- tci_normalized: mean over the push steps of the paper's normalised, shape-only TCI
  (`manidp.manipulability.tci`) of the observed BME (W = I) along the task's directions and kinds,
  equal weights. Null without push steps.
- bme_final: the BME (3x3) at the last step as a Mandel vector (6,), and bme_desired: the policy's
  profile mean there (null without a profile); Fig. 6 of the paper draws the two.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import torch

from manidp.manipulability.tci import capacity_margin, tci
from manidp.robot.aloha import ARM_JOINTS, SIDES
from manidp.sim.env import BimanualEnv
from manidp.spd.mandel import mandel

PUSH_EFFORT = 0.25
"""Default effort (fraction of the limiting joint quantity) from which a step counts as pushing."""


class EffortProbe:
    """Reads the 12 arm joints' effort (torque or speed over its limit, the task's `limit`) from an env."""

    def __init__(self, env: BimanualEnv) -> None:
        m = env.model
        self.env, self.limit = env, env.task.info.limit
        joints = [m.joint(f"vx300s_{s}/{j}").id for s in SIDES for j in ARM_JOINTS]
        by_joint = {
            int(m.actuator_trnid[i, 0]): i
            for i in range(m.nu)
            if m.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT
        }
        self._actuators = np.array([by_joint[j] for j in joints])
        self._dofs = np.array([m.jnt_dofadr[j] for j in joints])
        self._torque_limit = env.torque_limits
        self._speed_limit = env.speed_limits

    def __call__(self) -> float:
        """max over the arm joints of |torque| / torque limit (or |speed| / speed limit), now."""
        d = self.env.data
        if self.limit == "speed":
            return float((np.abs(d.qvel[self._dofs]) / self._speed_limit).max())
        return float((np.abs(d.actuator_force[self._actuators]) / self._torque_limit).max())


@dataclass
class TaskMetrics:
    """The figures of one episode (see the module docstring)."""

    push_steps: int
    capacity_margin: float | None
    capacity_margin_min: float | None
    tci_normalized: float | None
    bme_final: list[float]
    bme_desired: list[float] | None

    def to_record(self) -> dict[str, Any]:
        return dict(self.__dict__)


def episode_task_metrics(
    env: BimanualEnv,
    qpos: np.ndarray,
    bme: np.ndarray,
    effort: np.ndarray,
    desired_final: torch.Tensor | None = None,
    push_effort: float = PUSH_EFFORT,
) -> TaskMetrics:
    """Figures of an episode from its per-step qpos (T, 14), BMEs (T, 3, 3) and effort (T,), in env's
    task; `desired_final` (3, 3) the profile mean at the last step, or None."""
    info = env.task.info
    push = np.asarray(effort) >= push_effort
    final = [float(v) for v in mandel(torch.as_tensor(bme[-1], dtype=torch.float64))]
    desired = None if desired_final is None else [float(v) for v in mandel(desired_final.double())]
    if not push.any():
        return TaskMetrics(0, None, None, None, final, desired)
    q = np.asarray(qpos, dtype=np.float64)[push]
    margin = capacity_margin(env.transmission_ratios(q), torch.tensor(info.demands, dtype=torch.float64))
    shape = tci(torch.as_tensor(bme[push], dtype=torch.float64), info.directions, info.kinds)
    return TaskMetrics(
        push_steps=int(push.sum()),
        capacity_margin=float(margin.mean()),
        capacity_margin_min=float(margin.min()),
        tci_normalized=float(shape.mean()),
        bme_final=final,
        bme_desired=desired,
    )
