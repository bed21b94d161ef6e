"""Safety on every action a policy returns: NaN rejection, the robot's joint limits, and a maximum
joint step per control period (X-Trainer's tools use 0.17 rad at 10 Hz).

Actions are absolute targets in the 14-value layout `[left joints 1..6, left gripper, right joints
1..6, right gripper]` (radians; grippers in [0, 1]). The step limit applies to the arm joints and
is measured from a reference: the previous returned action, or at the first step of an episode the
measured qpos, when given. `SafePolicy` wraps any policy so its `select_action` is always filtered
and `last_report` says which limit was applied.

The rules, in order (`ActionSafety.__call__`):
1. An action that is not 14 finite values is refused (`UnsafeActionError`).
2. A measured qpos, whenever given, must be 14 finite values, and each arm joint may lie outside
   its limits by at most `qpos_tolerance` rad (default: the step limit, else 0.17 rad): a reading
   further out is refused (`UnsafeStateError`), since no action within the limits is within one
   step of it (a sensor or calibration fault). Arm joints outside by less are named in the
   report's `qpos_outside`; grippers are not checked (they are never step-limited).
3. The action is clipped to the joint limits (`clipped`).
4. The step limit is applied from the reference clamped into the joint limits (`step_limited`);
   both ends lie within the limits, so the result does too.
5. A final clip to the limits guards against rounding: the returned action lies within the joint
   limits, always, whatever the reference.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from manidp.errors import InvalidInputError, ShapeError

ARM = np.r_[0:6, 7:13]
GRIPPERS = np.array([6, 13])
DEFAULT_MAX_STEP = 0.17  # rad per control period


class UnsafeActionError(InvalidInputError):
    """A policy returned an action that cannot be made safe (NaN or inf)."""


class UnsafeStateError(InvalidInputError):
    """The robot reported a joint position no safe action can be measured from (NaN, inf, or far
    outside the joint limits)."""


@dataclass(frozen=True)
class SafetyLimits:
    """lower / upper: (14,) bounds of the action (grippers [0, 1]); max_step: rad per control
    period on the arm joints (None: no step limit)."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    max_step: float | None = DEFAULT_MAX_STEP

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.lower, dtype=np.float64), np.asarray(self.upper, dtype=np.float64)
        if lo.shape != (14,) or hi.shape != (14,):
            raise ShapeError(f"safety limits need 14 lower and upper bounds, got {lo.shape} and {hi.shape}")
        if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (lo <= hi).all()):
            raise InvalidInputError("safety limits must be finite with lower <= upper")
        if self.max_step is not None and not (np.isfinite(self.max_step) and self.max_step > 0):
            raise InvalidInputError(f"max_step must be a positive number of radians, got {self.max_step}")

    @classmethod
    def for_robot(cls, robot: str, max_step: float | None = DEFAULT_MAX_STEP) -> SafetyLimits:
        """The joint limits of a built-in robot ("aloha", "nova2_xtrainer"), grippers in [0, 1]."""
        from manidp.robot.dual_arm import DualArm

        arm = DualArm.named(robot)
        if arm.limits is None:
            raise InvalidInputError(f"robot {robot!r} declares no joint limits; give SafetyLimits explicitly")
        lo, hi = arm.limits.lower.numpy(), arm.limits.upper.numpy()  # (2, 6)
        lower = np.concatenate([lo[0], [0.0], lo[1], [0.0]])
        upper = np.concatenate([hi[0], [1.0], hi[1], [1.0]])
        return cls(tuple(lower.tolist()), tuple(upper.tolist()), max_step)

    def to_dict(self) -> dict[str, Any]:
        return {"lower": list(self.lower), "upper": list(self.upper), "max_step": self.max_step}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SafetyLimits:
        unknown = set(d) - {"lower", "upper", "max_step"}
        if unknown:
            raise InvalidInputError(f"unknown safety limit keys {sorted(unknown)}")
        return cls(tuple(d["lower"]), tuple(d["upper"]), d.get("max_step", DEFAULT_MAX_STEP))


@dataclass
class SafetyReport:
    """Which joints (indices into the 14 values) a limit changed, and by how much at most (rad);
    `qpos_outside`: the arm joints the measured qpos put outside the limits (within tolerance)."""

    clipped: list[int] = field(default_factory=list)
    step_limited: list[int] = field(default_factory=list)
    largest_change: float = 0.0
    qpos_outside: list[int] = field(default_factory=list)

    @property
    def applied(self) -> bool:
        return bool(self.clipped or self.step_limited)

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "applied": self.applied}


class ActionSafety:
    """Filters a stream of actions by the rules of the module docstring; `reset()` at every
    episode start. `qpos_tolerance`: how far (rad) a measured arm joint may lie outside its limits
    before the reading is refused (default: the step limit, else 0.17)."""

    def __init__(self, limits: SafetyLimits, qpos_tolerance: float | None = None) -> None:
        self.limits = limits
        self._lower = np.asarray(limits.lower, dtype=np.float64)
        self._upper = np.asarray(limits.upper, dtype=np.float64)
        if qpos_tolerance is None:
            qpos_tolerance = limits.max_step if limits.max_step is not None else DEFAULT_MAX_STEP
        if not (np.isfinite(qpos_tolerance) and qpos_tolerance >= 0):
            raise InvalidInputError(f"qpos_tolerance must be >= 0 rad, got {qpos_tolerance}")
        self.qpos_tolerance = float(qpos_tolerance)
        self.reset()

    def reset(self) -> None:
        self._previous: np.ndarray | None = None

    def check_qpos(self, qpos: Any) -> tuple[np.ndarray, list[int]]:
        """The measured qpos (14,) as float64 and the arm joints outside the limits (within the
        tolerance); a reading that is not 14 finite values, or further out, raises UnsafeStateError."""
        q = np.asarray(qpos, dtype=np.float64)
        if q.shape != (14,):
            raise ShapeError(f"qpos for the safety check has shape {q.shape}; expected (14,)")
        bad = np.flatnonzero(~np.isfinite(q))
        if bad.size:
            raise UnsafeStateError(
                f"the measured qpos holds NaN or inf at indices {bad.tolist()}; no action is sent"
            )
        excess = np.maximum(self._lower - q, q - self._upper)[ARM]
        far = ARM[excess > self.qpos_tolerance]
        if far.size:
            j = int(far[0])
            raise UnsafeStateError(
                f"the measured qpos[{j}] = {q[j]:.6g} lies outside the joint limits "
                f"[{self._lower[j]:.6g}, {self._upper[j]:.6g}] by more than {self.qpos_tolerance:g} rad "
                f"(indices {far.tolist()}); the reading is refused (a sensor or calibration fault?)"
            )
        return q, ARM[excess > 0].tolist()

    def __call__(self, action: Any, qpos: Any | None = None) -> tuple[np.ndarray, SafetyReport]:
        """The safe action (14,), within the joint limits, and what was done. `qpos` (14,), the
        measured joints, is checked whenever given and is the step limit's reference at the first
        action after `reset()`."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (14,):
            raise ShapeError(f"action has shape {a.shape}; expected (14,)")
        if not np.isfinite(a).all():
            raise UnsafeActionError(
                f"the policy returned NaN or inf at indices {np.flatnonzero(~np.isfinite(a)).tolist()}; "
                "the action is refused"
            )
        report = SafetyReport()
        measured = None
        if qpos is not None:
            measured, report.qpos_outside = self.check_qpos(qpos)
        safe = np.clip(a, self._lower, self._upper)
        report.clipped = np.flatnonzero(safe != a).tolist()
        reference = self._previous if self._previous is not None else measured
        if reference is not None and self.limits.max_step is not None:
            reference = np.clip(reference, self._lower, self._upper)
            step = safe[ARM] - reference[ARM]
            limited = np.clip(step, -self.limits.max_step, self.limits.max_step)
            report.step_limited = ARM[np.flatnonzero(limited != step)].tolist()
            safe[ARM] = reference[ARM] + limited
            safe = np.clip(safe, self._lower, self._upper)  # rounding only: both ends lie within
        report.largest_change = float(np.abs(safe - a).max())
        self._previous = safe.copy()
        return safe, report


class SafePolicy:
    """Any policy whose `select_action` goes through `ActionSafety`; other attributes pass through."""

    def __init__(self, policy: Any, limits: SafetyLimits) -> None:
        self.policy, self.safety = policy, ActionSafety(limits)
        self.last_report = SafetyReport()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.policy, name)

    def reset(self) -> None:
        self.policy.reset()
        self.safety.reset()
        self.last_report = SafetyReport()

    def select_action(self, obs: dict[str, Any], *args: Any, **kwargs: Any) -> np.ndarray:
        qpos = obs.get("qpos")
        if qpos is not None:
            self.safety.check_qpos(qpos)  # refuse a bad reading before the policy advances
        action = self.policy.select_action(obs, *args, **kwargs)
        safe, self.last_report = self.safety(action, qpos)
        return safe
