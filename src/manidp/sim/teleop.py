"""How a simulated teleoperator varies from one demonstration to the next.

An `OperatorStyle` is drawn once per demonstration from its seed and holds the operator's habits:
- the posture habit s0 in [0, 1] (0 the task-compatible end, 1 the incompatible end), which
  drifts by up to `drift` over the episode (`posture_at`);
- per phase, a duration factor in [0.75, 1.25] (`phase_steps`), a pause after it (none, or 1-4
  control steps, `pause_after`), and for approach phases now and then a small miss that the
  operator corrects (`correction`: a joint-space offset, rad, that grows and vanishes again);
- smooth setpoint noise: an AR(1) process per arm joint at 10 Hz, standard deviation
  `noise_std` (rad), correlation `noise_correlation` per step (`SetpointNoise`).
Every draw is a pure function of (seed, phase index), so a demonstration is reproducible and
adding a phase to a task does not change the draws of the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DURATION_RANGE = (0.75, 1.25)
PAUSE_PROBABILITY = 0.35
PAUSE_STEPS = (1, 4)
CORRECTION_PROBABILITY = 0.3
CORRECTION_STD = 0.03  # rad per arm joint, the size of a corrected miss
NOISE_STD_RANGE = (0.003, 0.01)  # rad
NOISE_CORRELATION = 0.85  # per 0.1 s step: noise that wanders over about a second
DRIFT_RANGE = 0.08  # the posture habit drifts by up to this much over an episode
DRIFT_STEPS = 100  # control steps over which the drift builds up
ARM_INDEX = np.r_[0:6, 7:13]  # the 12 arm joints in the 14-vector


@dataclass(frozen=True)
class OperatorStyle:
    """One demonstration's operator habits; `draw` makes one from a seed and a posture habit."""

    seed: int
    posture: float
    noise_std: float
    noise_correlation: float
    drift: float

    @classmethod
    def draw(cls, seed: int, posture: float) -> OperatorStyle:
        if not 0.0 <= posture <= 1.0:
            raise ValueError(f"posture must lie in [0, 1], got {posture}")
        rng = np.random.default_rng([seed, 1307])
        return cls(
            seed=int(seed),
            posture=float(posture),
            noise_std=float(rng.uniform(*NOISE_STD_RANGE)),
            noise_correlation=NOISE_CORRELATION,
            drift=float(rng.uniform(-DRIFT_RANGE, DRIFT_RANGE)),
        )

    @classmethod
    def steady(cls, posture: float) -> OperatorStyle:
        """A machine-like operator: nominal timing, no pauses, corrections, noise or drift."""
        return cls(seed=-1, posture=float(posture), noise_std=0.0, noise_correlation=0.0, drift=0.0)

    @property
    def varies(self) -> bool:
        return self.seed >= 0

    def _rng(self, phase: int, what: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, 1307, phase, what])

    def posture_at(self, step: int) -> float:
        """The posture s at control step `step`: the habit plus its drift, within [0, 1]."""
        return float(np.clip(self.posture + self.drift * min(step / DRIFT_STEPS, 1.0), 0.0, 1.0))

    def phase_steps(self, phase: int, nominal: int) -> int:
        """This operator's duration (control steps, >= 1) of phase `phase`, nominally `nominal`."""
        if not self.varies:
            return max(1, int(nominal))
        return max(1, round(nominal * self._rng(phase, 0).uniform(*DURATION_RANGE)))

    def pause_after(self, phase: int) -> int:
        """Control steps the operator rests at the end of phase `phase` (0 for most phases)."""
        if not self.varies:
            return 0
        rng = self._rng(phase, 1)
        return (
            int(rng.integers(PAUSE_STEPS[0], PAUSE_STEPS[1] + 1)) if rng.uniform() < PAUSE_PROBABILITY else 0
        )

    def correction(self, phase: int) -> np.ndarray:
        """(14,) joint-space miss (rad, zero on the grippers) of an approach phase, or zeros."""
        out = np.zeros(14)
        if not self.varies:
            return out
        rng = self._rng(phase, 2)
        if rng.uniform() < CORRECTION_PROBABILITY:
            out[ARM_INDEX] = rng.normal(0.0, CORRECTION_STD, 12)
        return out


class SetpointNoise:
    """Smooth setpoint noise (14,) [rad, zero on the grippers]: an AR(1) process per arm joint with
    the style's standard deviation and correlation, started at its stationary distribution."""

    def __init__(self, style: OperatorStyle) -> None:
        self.std, self.rho = style.noise_std, style.noise_correlation
        self.rng = np.random.default_rng([style.seed, 1307, 99]) if style.varies else None
        self.value = np.zeros(14)
        if self.rng is not None:
            self.value[ARM_INDEX] = self.rng.normal(0.0, self.std, 12)

    def __call__(self) -> np.ndarray:
        if self.rng is None:
            return self.value
        innovation = self.rng.normal(0.0, self.std * np.sqrt(1.0 - self.rho**2), 12)
        self.value[ARM_INDEX] = self.rho * self.value[ARM_INDEX] + innovation
        return self.value.copy()
