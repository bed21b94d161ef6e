"""Scripted experts: waypoint plans solved by IK, with a posture parameter.

A task's `expert_plan` turns the first observation and a posture value s in [0, 1] into joint-space
waypoints (control step, 14-vector); the expert follows them with minimum-jerk blending.
s = 0 is the task-compatible end of the posture range and s = 1 the incompatible end;
"compatible" draws s from [0, 0.25], "incompatible" from [0.75, 1].
"""

from __future__ import annotations

from typing import Any

import numpy as np

from manidp.errors import InvalidInputError
from manidp.robot import DualArm
from manidp.sim.tasks import TASKS, Task

POSTURE_RANGES = {"compatible": (0.0, 0.25), "incompatible": (0.75, 1.0)}


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


class WaypointExpert:
    """Follows joint waypoints [(step, q14), ...] planned at the first observation of an episode."""

    def __init__(self, task: Task, posture: str | float, seed: int | None = None) -> None:
        if isinstance(posture, str):
            if posture not in POSTURE_RANGES:
                raise InvalidInputError(
                    f"posture must be 'compatible', 'incompatible' or a number in [0, 1], got {posture!r}"
                )
        elif not 0.0 <= float(posture) <= 1.0:
            raise InvalidInputError(f"posture must lie in [0, 1], got {posture}")
        self.task, self.posture, self.seed = task, posture, seed
        self.arm = DualArm.aloha()
        self.rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        """Forget the plan; the next call plans from its observation (and draws a new posture)."""
        self._plan: list[tuple[int, np.ndarray]] | None = None
        self._step = 0
        if isinstance(self.posture, str):
            self.s = float(self.rng.uniform(*POSTURE_RANGES[self.posture]))
        else:
            self.s = float(self.posture)

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        if self._plan is None:
            self._plan = self.task.expert_plan(self.arm, obs, self.s)
        k = self._step
        self._step += 1
        for (k0, q0), (k1, q1) in zip(self._plan[:-1], self._plan[1:], strict=True):
            if k < k1:
                return q0 + _min_jerk((k + 1 - k0) / (k1 - k0)) * (q1 - q0)
        return self._plan[-1][1].copy()


def make_expert(task: str, posture: str | float = "compatible", seed: int | None = None) -> WaypointExpert:
    """The scripted expert of `task`; see the module docstring for `posture`."""
    if task not in TASKS:
        raise InvalidInputError(f"unknown task {task!r}; expected one of {sorted(TASKS)}")
    return WaypointExpert(TASKS[task](), posture, seed)
