"""Running episodes: one policy in one environment (`EpisodeRunner`), by seed, to the JSONL
records of `manidp.eval.policy_eval`; the seeded generator of each episode; the worker-process side
of parallel evaluation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from time import perf_counter
from typing import Any

import numpy as np
import torch

from manidp.errors import InvalidInputError, ShapeError
from manidp.eval.eval_config import FPS, EvalConfig
from manidp.eval.task_metrics import EffortProbe, episode_task_metrics
from manidp.policies.safety import ActionSafety, SafetyLimits
from manidp.sim.env import BimanualEnv
from manidp.sim.rollout import run_episode
from manidp.spd.riemann import distance_sq
from manidp.utils.process import die_with_parent

TASK_KEYS = (
    "push_steps",
    "capacity_margin",
    "capacity_margin_min",
    "tci_normalized",
    "bme_final",
    "bme_desired",
)
"""The task figures of a record (`manidp.eval.task_metrics`), beside `run_folder.RECORD_KEYS`."""
SAFETY_KEYS = (
    "safety_clipped_steps",
    "safety_step_limited_steps",
    "safety_qpos_outside_steps",
    "safety_largest_change",
)
"""The safety counts of a record of an evaluation with `EvalConfig.safety`."""


def episode_generator(seed: int, sampling_seed: int = 0) -> torch.Generator:
    """The torch.Generator handed to the policy in the episode of `seed`."""
    state = np.random.SeedSequence([seed, sampling_seed, 0x6D616E69]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def policy_name(policy: Any) -> str:
    return str(getattr(policy, "name", None) or type(policy).__name__)


def check_policy(policy: Any) -> Any:
    missing = [m for m in ("reset", "select_action") if not callable(getattr(policy, m, None))]
    if missing:
        raise InvalidInputError(
            f"make_policy() returned a {type(policy).__name__} without {' and '.join(missing)}; expected "
            "an object with reset() and select_action(obs, generator=None) -> np.ndarray (14,)"
        )
    profile = getattr(policy, "profile", None)
    if profile is not None and not callable(getattr(profile, "regress", None)):
        raise InvalidInputError(
            f"policy {policy_name(policy)!r} has a profile of type {type(profile).__name__}; expected an "
            "SPDGMM (with regress(t) -> (means, covariances)) or None"
        )
    return policy


class EpisodeRunner:
    """One policy in one environment: runs episodes by seed and returns their JSONL records."""

    def __init__(self, policy: Any, cfg: EvalConfig) -> None:
        self.policy, self.cfg = check_policy(policy), cfg
        self.name = cfg.label or policy_name(policy)
        self.env = BimanualEnv(cfg.task, cameras=cfg.cameras, image_size=cfg.image_size)
        self.effort = EffortProbe(self.env)
        self.safety = None if cfg.safety is None else ActionSafety(SafetyLimits.from_dict(cfg.safety))
        steps = self.env.task.info.episode_steps
        profile = getattr(policy, "profile", None)
        self.profile_means = None
        if profile is not None:
            t = torch.arange(steps, dtype=torch.float64) / FPS
            means, _ = profile.regress(t)
            self.profile_means = torch.as_tensor(means, dtype=torch.float64)
            if self.profile_means.shape != (steps, 3, 3):
                raise ShapeError(
                    f"policy {self.name!r}: profile.regress(t) gave means of shape "
                    f"{tuple(self.profile_means.shape)} for {steps} times; expected ({steps}, 3, 3)"
                )

    def close(self) -> None:
        self.env.close()

    def run(self, seed: int, video: bool = False) -> dict[str, Any]:
        cfg, env, policy = self.cfg, self.env, self.policy
        gen = episode_generator(seed, cfg.sampling_seed)
        frames: list[np.ndarray] = []
        effort: list[float] = []  # at the observation before each action
        limited: dict[str, Any] = dict.fromkeys(SAFETY_KEYS, 0)
        limited["safety_largest_change"] = 0.0
        step = 0

        def act(obs: dict[str, Any]) -> np.ndarray:
            nonlocal step
            effort.append(self.effort())
            if video:
                frames.append(self._frame(obs))
            if self.safety is not None:
                try:
                    self.safety.check_qpos(obs["qpos"])
                except InvalidInputError as err:
                    raise type(err)(f"safety at step {step} of seed {seed}: {err}") from err
            action = policy.select_action(obs, generator=gen)
            if isinstance(action, torch.Tensor):
                action = action.detach().cpu().numpy()
            if self.safety is not None:
                action, report = self.safety(action, obs["qpos"])
                limited["safety_qpos_outside_steps"] += bool(report.qpos_outside)
                limited["safety_clipped_steps"] += bool(report.clipped)
                limited["safety_step_limited_steps"] += bool(report.step_limited)
                limited["safety_largest_change"] = max(
                    limited["safety_largest_change"], report.largest_change
                )
            try:
                a = env.check_action(action)  # the environment's own checks, with the episode's context
            except (ShapeError, InvalidInputError) as err:
                raise type(err)(f"policy {self.name!r} at step {step} of seed {seed}: {err}") from err
            step += 1
            return a

        start = perf_counter()
        policy.reset()
        if self.safety is not None:
            self.safety.reset()
        rec = run_episode(env, act, seed)
        wall = perf_counter() - start
        if video:
            frames.append(self._frame(None))
            from manidp.viz.video import write_video

            write_video(cfg.out / "videos" / f"episode_{seed}.mp4", np.stack(frames), fps=FPS)
        bme_distance = None
        if self.profile_means is not None:
            d2 = distance_sq(self.profile_means, torch.from_numpy(rec.bme), validate=False)
            if not bool(torch.isfinite(d2).all()):
                bad = torch.flatnonzero(~torch.isfinite(d2)).tolist()
                raise InvalidInputError(
                    f"seed {seed}: the BME distance to the profile of {self.name!r} is not finite at steps "
                    f"{bad}; the BME or the profile mean is not SPD there"
                )
            bme_distance = float(d2.mean())
        tci = rec.mean_tci
        if not math.isfinite(tci):
            raise InvalidInputError(f"seed {seed}: the task compatibility index is not finite")
        task = episode_task_metrics(
            env,
            rec.qpos,
            rec.bme,
            np.asarray(effort),
            None if self.profile_means is None else self.profile_means[-1],
            cfg.push_effort,
        )
        return {
            "seed": int(seed),
            "success": bool(rec.success),
            "tci": tci,
            "bme_distance": bme_distance,
            "difficulty": float(rec.difficulty),
            "steps": len(rec.action),
            "wall_s": round(wall, 4),
            **task.to_record(),
            **(limited if self.safety is not None else {}),
        }

    def _frame(self, obs: dict[str, Any] | None) -> np.ndarray:
        camera = self.cfg.camera
        if obs is not None and camera in obs.get("images", {}):
            return np.asarray(obs["images"][camera])
        return self.env.render_camera(camera)


# ------------------------------------------------------------------ worker processes
_WORKER: dict[str, EpisodeRunner] = {}


def init_worker(make_policy: Callable[[], Any], cfg: EvalConfig) -> None:
    die_with_parent()  # a killed evaluation leaves no orphaned workers
    torch.set_num_threads(1)  # one core per worker
    _WORKER["runner"] = EpisodeRunner(make_policy(), cfg)


def run_in_worker(seed: int, video: bool) -> dict[str, Any]:
    return _WORKER["runner"].run(seed, video)
