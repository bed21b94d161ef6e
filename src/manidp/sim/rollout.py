"""Running a policy in an environment and recording what happened, step by step at 10 Hz."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from manidp.data.episodes import write_episode
from manidp.sim.env import BimanualEnv

Policy = Callable[[dict[str, Any]], np.ndarray]


@dataclass
class EpisodeRecord:
    """One episode: per-step arrays (T = episode steps) and the outcome."""

    task: str
    seed: int
    qpos: np.ndarray  # (T, 14), observation before each action
    qvel: np.ndarray  # (T, 14)
    action: np.ndarray  # (T, 14)
    object_state: np.ndarray  # (T, k)
    bme: np.ndarray  # (T, 3, 3)
    tci: np.ndarray  # (T,)
    success: bool
    difficulty: float
    images: dict[str, np.ndarray] = field(default_factory=dict)  # camera -> (T, H, W, 3) uint8
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def mean_tci(self) -> float:
        return float(self.tci.mean())

    def save(self, path: str | Path) -> Path:
        """Native HDF5 episode: the ALOHA layout plus object_state, bme, tci and attributes."""
        extra = {
            "/observations/object_state": self.object_state,
            "/observations/bme": self.bme,
            "/observations/tci": self.tci,
        }
        for cam, frames in self.images.items():
            extra[f"/observations/images/{cam}"] = frames
        attrs = {
            "task": self.task,
            "seed": self.seed,
            "success": self.success,
            "difficulty": self.difficulty,
            **self.attrs,
        }
        return write_episode(
            path, self.qpos, qvel=self.qvel, action=self.action, fps=10.0, attrs=attrs, extra=extra
        )


def run_episode(
    env: BimanualEnv,
    policy: Policy,
    seed: int,
    record_images: bool = False,
    until_done: bool = False,
    options: dict[str, Any] | None = None,
) -> EpisodeRecord:
    """Reset with `seed` (and `options`), run `policy` for the task's episode length, return the
    record. With `until_done` the episode ends early once the policy's `done` attribute is true
    (a scripted expert that has finished: demonstrations then differ in length, as teleoperated
    ones do)."""
    obs, info = env.reset(seed=seed, options=options)
    rows: dict[str, list] = {k: [] for k in ("qpos", "qvel", "action", "object_state", "bme", "tci")}
    frames: dict[str, list] = {c: [] for c in env.cameras} if record_images else {}
    for _ in range(env.task.info.episode_steps):
        action = np.asarray(policy(obs), dtype=np.float64)
        for key in ("qpos", "qvel", "object_state", "bme"):
            rows[key].append(obs[key])
        rows["tci"].append(info["tci"])
        rows["action"].append(action)
        for cam in frames:
            frames[cam].append(obs["images"][cam])
        obs, _, _, _, info = env.step(action)
        if until_done and getattr(policy, "done", False):
            break
    return EpisodeRecord(
        task=env.task.info.name,
        seed=seed,
        **{k: np.asarray(v) for k, v in rows.items()},
        success=bool(info["success"]),
        difficulty=float(info["difficulty"]),
        images={c: np.asarray(f, dtype=np.uint8) for c, f in frames.items()},
    )


def replay_actions(env: BimanualEnv, actions: np.ndarray, seed: int) -> tuple[bool, float]:
    """Open-loop replay of actions (T, 14) from `seed` (the recording's own seed: a determinism
    check; another seed: does the task need feedback?): (success after T steps, mean TCI)."""
    _, info = env.reset(seed=seed)
    tcis = []
    for action in actions:
        tcis.append(info["tci"])
        _, _, _, _, info = env.step(action)
    return bool(info["success"]), float(np.mean(tcis))
