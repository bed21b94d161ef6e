"""Scripted experts that act like teleoperators: closed-loop phases with an operator's habits.

A task's `expert_phases(arm, obs, style)` returns its `Phase`s. Each phase has a nominal duration
and a `target`: the 14-vector setpoint where the phase ends, computed again at every control step
from the current observation (object pose, gripper opening, ...), so the expert follows an object
that moves and re-plans when it is pushed. The expert blends from the setpoint it held when the
phase began toward the current target with a minimum-jerk profile over the phase's duration, then
holds the target until the phase's `until` test passes (a grasp closed, an object lifted) or
`max_wait` extra steps have gone by.

The operator (`manidp.sim.teleop.OperatorStyle`, drawn from the seed) varies what a script would
not: phase durations (+-25 %), pauses, corrected misses on approach phases, smooth setpoint noise,
and the posture habit s in [0, 1] (0 the task-compatible end, 1 the incompatible end), which drifts
a little within the episode; `ExpertState.s` is the posture at the current step. "compatible"
draws the habit from [0, 0.25], "incompatible" from [0.75, 1]; a number sets it.
`style="steady"` turns the variation off (nominal timing, no noise), for tests.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from manidp.errors import InvalidInputError
from manidp.robot import DualArm
from manidp.sim.teleop import OperatorStyle, SetpointNoise

if TYPE_CHECKING:
    from manidp.sim.tasks import Task

POSTURE_RANGES = {"compatible": (0.0, 0.25), "incompatible": (0.75, 1.0)}
STYLES = ("operator", "steady")
ARM_SLICES = {"left": slice(0, 6), "right": slice(7, 13)}


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


@dataclass
class ExpertState:
    """What a phase's target and test see at a control step.

    obs: the current observation; s: the posture at this step; start: (14,) the setpoint held when
    the phase began; progress: elapsed fraction of the phase's duration, in [0, 1]; step: the
    episode's control step; memo: a dict the task's phases share over the episode (e.g. where an
    object was when it was grasped)."""

    arm: DualArm
    obs: dict[str, Any]
    s: float
    start: np.ndarray
    progress: float
    step: int
    phase: str
    memo: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Phase:
    """One phase of an expert: `steps` nominal control steps toward `target(state)` (14,), then
    held until `until(state)` is true or `max_wait` more steps have passed. `correct`: an approach
    the operator may miss a little and correct (True: both arms; "left" or "right": that arm only,
    e.g. while the other holds an object still); `noise`: setpoint noise is added."""

    name: str
    steps: int
    target: Callable[[ExpertState], np.ndarray]
    until: Callable[[ExpertState], bool] | None = None
    max_wait: int = 15
    correct: bool | str = False
    noise: bool = True


class ClosedLoopExpert:
    """The scripted expert of a task: call it with each observation; `done` once its last phase
    has finished (it then holds its last target)."""

    def __init__(
        self, task: Task, posture: str | float, seed: int | None = None, style: str = "operator"
    ) -> None:
        if isinstance(posture, str):
            if posture not in POSTURE_RANGES:
                raise InvalidInputError(
                    f"posture must be 'compatible', 'incompatible' or a number in [0, 1], got {posture!r}"
                )
        elif not 0.0 <= float(posture) <= 1.0:
            raise InvalidInputError(f"posture must lie in [0, 1], got {posture}")
        if style not in STYLES:
            raise InvalidInputError(f"style must be one of {STYLES}, got {style!r}")
        self.task, self.posture, self.seed, self.style_kind = task, posture, seed, style
        self.arm = DualArm.aloha()
        # its own stream: the environment's is default_rng(seed), whose first draw is the hidden
        # difficulty, and the posture habit must not be tied to it
        self.rng = np.random.default_rng(None if seed is None else [seed, 4111])
        self.reset()

    def reset(self) -> None:
        """Forget the episode; the next call plans from its observation (and draws a new habit)."""
        if isinstance(self.posture, str):
            self.s = float(self.rng.uniform(*POSTURE_RANGES[self.posture]))
        else:
            self.s = float(self.posture)
        seed = 0 if self.seed is None else int(self.seed)
        self.style = (
            OperatorStyle.draw(seed, self.s)
            if self.style_kind == "operator"
            else OperatorStyle.steady(self.s)
        )
        self._noise = SetpointNoise(self.style)
        self._phases: list[Phase] | None = None
        self._memo: dict[str, Any] = {}
        self._step = 0
        self.done = False
        self.phase_log: list[tuple[str, int]] = []  # (phase name, the step it began)

    def _begin(self, index: int, start: np.ndarray) -> None:
        self._index, self._k, self._start = index, 0, start.copy()
        if index < len(self._phases):
            phase = self._phases[index]
            self._steps = self.style.phase_steps(index, phase.steps)
            self._pause = self.style.pause_after(index)
            self._miss = self.style.correction(index) if phase.correct else np.zeros(14)
            if phase.correct in ARM_SLICES:
                keep = np.zeros(14)
                keep[ARM_SLICES[phase.correct]] = 1.0
                self._miss = self._miss * keep
            self.phase_log.append((phase.name, self._step))

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        if self._phases is None:
            self._phases = self.task.expert_phases(self.arm, obs, self.style)
            if not self._phases:
                raise InvalidInputError(f"task {self.task.info.name!r} gave no expert phases")
            self._last = np.asarray(obs["qpos"], dtype=np.float64).copy()
            self._begin(0, self._last)
        command = self._command(obs)
        self._step += 1
        self._last = command
        return command.copy()

    def _state(self, obs: dict[str, Any], name: str) -> ExpertState:
        progress = min(self._k / self._steps, 1.0) if self._index < len(self._phases) else 1.0
        return ExpertState(
            self.arm,
            obs,
            self.style.posture_at(self._step),
            self._start,
            progress,
            self._step,
            name,
            self._memo,
        )

    def _command(self, obs: dict[str, Any]) -> np.ndarray:
        while self._index < len(self._phases):
            phase = self._phases[self._index]
            state = self._state(obs, phase.name)
            held = self._k - self._steps - self._pause  # steps past the phase's duration and pause
            if held < 0 or (not (phase.until is None or phase.until(state)) and held < phase.max_wait):
                break
            self._begin(self._index + 1, self._last)
        if self._index >= len(self._phases):
            self.done = True
            phase = self._phases[-1]
            state = self._state(obs, phase.name)
            command = np.asarray(phase.target(state), dtype=np.float64) + (
                self._noise() if phase.noise else 0.0
            )
            command[[6, 13]] = np.clip(command[[6, 13]], 0.0, 1.0)
            return command
        target = np.asarray(phase.target(state), dtype=np.float64)
        blend = _min_jerk((self._k + 1) / self._steps)
        command = self._start + blend * (target - self._start)
        command = command + self._miss * np.sin(np.pi * min((self._k + 1) / self._steps, 1.0))
        if phase.noise:
            command = command + self._noise()
        self._k += 1
        command[[6, 13]] = np.clip(command[[6, 13]], 0.0, 1.0)
        return command


def make_expert(
    task: str, posture: str | float = "compatible", seed: int | None = None, style: str = "operator"
) -> ClosedLoopExpert:
    """The scripted expert of `task`; see the module docstring for `posture` and `style`."""
    from manidp.sim.tasks import TASKS  # the tasks build their phases from this module

    if task not in TASKS:
        raise InvalidInputError(f"unknown task {task!r}; expected one of {sorted(TASKS)}")
    return ClosedLoopExpert(TASKS[task](), posture, seed, style)
