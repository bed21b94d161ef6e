"""The in-memory form every robot-data reader returns: one recorded episode at its recording rate.

`RecordedEpisode` holds what a recorder wrote (ALOHA / X-Trainer HDF5, LeRobot parquet + video,
the native episodes): arrays in the 14-value layout of DESIGN (`[left joints 1..6, left gripper,
right joints 1..6, right gripper]`, radians, grippers in [0, 1]), camera frames, the rate and
free-form attributes. `downsample` brings it to the policy rate (10 Hz), `to_episode` to the
training `Episode` (BMEs computed from qpos where the recording has none).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from manidp.data.dataset import Episode
from manidp.errors import FileFormatError, InvalidInputError, ShapeError

POLICY_FPS = 10.0


@dataclass
class RecordedEpisode:
    """qpos, qvel, action (T, 14) float64; effort (T, 14) or None; base_action (T, k) or None;
    object_state (T, k) (k may be 0); bme (T, 3, 3) or None; images: camera -> (T, H, W, 3) uint8;
    fps: recording rate [Hz]; source: where it came from (file, or dataset and episode index)."""

    qpos: np.ndarray
    action: np.ndarray
    fps: float
    source: str
    qvel: np.ndarray | None = None
    effort: np.ndarray | None = None
    base_action: np.ndarray | None = None
    object_state: np.ndarray | None = None
    bme: np.ndarray | None = None
    images: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.qpos = _matrix(self.qpos, "qpos", self.source)
        steps = len(self.qpos)
        self.action = _matrix(self.action, "action", self.source, steps)
        for name in ("qvel", "effort", "base_action", "object_state"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, _matrix(value, name, self.source, steps))
        if self.object_state is None:
            self.object_state = np.zeros((steps, 0))
        if self.bme is not None:
            self.bme = np.asarray(self.bme, dtype=np.float64)
            if self.bme.shape != (steps, 3, 3):
                raise ShapeError(f"{self.source}: bme must be ({steps}, 3, 3), got {self.bme.shape}")
        for cam, frames in self.images.items():
            if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) != steps:
                raise ShapeError(
                    f"{self.source}: images/{cam} must be ({steps}, H, W, 3) uint8, "
                    f"got {frames.shape} {frames.dtype}"
                )
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InvalidInputError(f"{self.source}: fps must be a positive number, got {self.fps}")

    def __len__(self) -> int:
        return len(self.qpos)

    def downsample(self, fps: float = POLICY_FPS, action_at: str = "block_end") -> RecordedEpisode:
        """The episode at `fps` (the recording rate divided by an integer).

        Observations are taken at steps 0, n, 2n, ... (n = recording fps / fps). The action of
        policy step k is the command the recorder issued last before the next observation
        (`action_at="block_end"`, step k n + n - 1: held for one policy period, it is the target the
        arm had reached by step (k + 1) n), or the first of the block ("block_start", step k n).
        """
        ratio = self.fps / fps
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-6:
            raise InvalidInputError(
                f"{self.source}: cannot downsample {self.fps} Hz to {fps} Hz (the ratio must be an integer)"
            )
        if action_at not in ("block_end", "block_start"):
            raise InvalidInputError(f"action_at must be 'block_end' or 'block_start', got {action_at!r}")
        if n == 1:
            return self
        obs = np.arange(0, len(self), n)
        act = np.minimum(obs + n - 1, len(self) - 1) if action_at == "block_end" else obs
        pick = lambda x: None if x is None else x[obs]  # noqa: E731
        return replace(
            self,
            qpos=self.qpos[obs],
            action=self.action[act],
            fps=fps,
            qvel=pick(self.qvel),
            effort=pick(self.effort),
            base_action=None if self.base_action is None else self.base_action[act],
            object_state=self.object_state[obs],
            bme=pick(self.bme),
            images={c: f[obs] for c, f in self.images.items()},
        )

    def to_episode(self, robot: str | None = None, kind: str = "bam") -> Episode:
        """The training `Episode`; `robot` (e.g. "aloha", "nova2_xtrainer") computes the BMEs from
        qpos when the recording has none."""
        bme = self.bme
        if bme is None:
            bme = compute_bme(self.qpos, robot, kind, self.source)
        return Episode(Path(self.source), self.qpos, self.action, self.object_state, bme, dict(self.images))


def compute_bme(qpos: np.ndarray, robot: str | None, kind: str, source: str) -> np.ndarray:
    """(T, 3, 3) BAM or BRM of a (T, 14) joint trajectory on the named robot."""
    from manidp.robot.dual_arm import DualArm

    if robot is None:
        raise FileFormatError(f"{source} has no BMEs; name the robot (e.g. robot='aloha') to compute them")
    if kind not in ("bam", "brm"):
        raise InvalidInputError(f"kind must be 'bam' or 'brm', got {kind!r}")
    arm = DualArm.named(robot)
    q = torch.from_numpy(np.asarray(qpos, dtype=np.float64))
    return (arm.bam(q) if kind == "bam" else arm.brm(q)).numpy()


def _matrix(value: Any, name: str, source: str, steps: int | None = None) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 1 and name in ("base_action", "object_state"):
        a = a[:, None]
    if a.ndim != 2 or (steps is not None and len(a) != steps):
        want = f"({steps}, n)" if steps is not None else "(T, n)"
        raise ShapeError(f"{source}: {name} must be {want}, got shape {a.shape}")
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))[0]
        raise InvalidInputError(
            f"{source}: {name} holds NaN or inf (first at step {bad[0]}, column {bad[1]})"
        )
    return a
