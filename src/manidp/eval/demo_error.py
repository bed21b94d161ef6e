"""How closely a policy reproduces recorded demonstrations when it is fed their observations.

Each episode is replayed to the policy step by step as its observation (teacher forcing: the
policy never sees what its own actions would have done), after `reset()`, and at every step its
action is compared with the recorded one. A policy that matches its demonstrations here but fails
in closed loop fails by compounding error; one that is already off here has not learned them.
Errors are absolute, per joint of the 14-value layout: radians for the arm joints, opening units
for the grippers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from manidp.data.dataset import Episode
from manidp.errors import InvalidInputError


@dataclass
class DemoError:
    """One episode's errors: |policy action - recorded action| (T, 14), and where it came from."""

    source: str
    errors: np.ndarray

    @property
    def mean_abs(self) -> np.ndarray:
        """(14,) mean over the steps."""
        return self.errors.mean(0)

    @property
    def arm_mean(self) -> float:
        """The mean over steps and the arm joints (all but each arm's gripper, the layout's last
        value per arm) [rad]."""
        n = self.errors.shape[1] // 2
        return float(np.delete(self.errors, [n - 1, 2 * n - 1], axis=1).mean())


def step_observation(episode: Episode, t: int) -> dict[str, Any]:
    """The environment-style observation (qpos, bme, object_state, images) of step t."""
    obs: dict[str, Any] = {
        "qpos": episode.qpos[t],
        "bme": episode.bme[t],
        "object_state": episode.object_state[t],
    }
    if episode.images:
        obs["images"] = {cam: frames[t] for cam, frames in episode.images.items()}
    return obs


def demonstration_error(policy: Any, episode: Episode, seed: int = 0) -> DemoError:
    """Feed `episode`'s observations to `policy` (reset first; any object with `reset()` and
    `select_action(obs, generator=...)`) and compare its actions with the recorded ones. The
    sampling noise comes from a generator seeded with `seed`, so the result is reproducible."""
    if len(episode) == 0:
        raise InvalidInputError(f"episode {episode.path} has no steps")
    generator = torch.Generator().manual_seed(seed)
    policy.reset()
    actions = np.array(
        [policy.select_action(step_observation(episode, t), generator=generator) for t in range(len(episode))]
    )
    if actions.shape != episode.action.shape:
        raise InvalidInputError(
            f"the policy's actions are {actions.shape[1:]} per step, the episode's {episode.action.shape[1:]}"
        )
    return DemoError(source=str(episode.path), errors=np.abs(actions - episode.action))


def summarize(results: Sequence[DemoError], joint_names: Sequence[str]) -> dict[str, Any]:
    """JSON-ready summary: per joint the mean over episodes of each episode's mean error and the
    largest single-step error; per episode its arm mean; the overall arm mean."""
    if not results:
        raise InvalidInputError("no episodes to summarise")
    if len(joint_names) != results[0].errors.shape[1]:
        raise InvalidInputError(f"{len(joint_names)} joint names for {results[0].errors.shape[1]} joints")
    means = np.array([r.mean_abs for r in results])
    peaks = np.array([r.errors.max(0) for r in results])
    return {
        "episodes": len(results),
        "arm_mean_abs_rad": float(np.mean([r.arm_mean for r in results])),
        "per_joint": {
            name: {"mean_abs": float(means[:, j].mean()), "max_abs": float(peaks[:, j].max())}
            for j, name in enumerate(joint_names)
        },
        "per_episode": [
            {"source": r.source, "steps": len(r.errors), "arm_mean_abs_rad": r.arm_mean} for r in results
        ],
    }
