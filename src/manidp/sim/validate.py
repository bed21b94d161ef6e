"""Task validity: does posture decide success? (DESIGN, "The simulation benchmark")

On fixed seeds: the expert with a task-compatible posture, with an incompatible one (same plan
otherwise), a do-nothing policy (holds the start posture), and an open-loop replay of recorded
compatible-expert demonstrations from their own seeds. Reports success rates in [0, 1] and
the mean TCI of each.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from manidp.sim.env import BimanualEnv
from manidp.sim.experts import make_expert
from manidp.sim.rollout import replay_actions, run_episode

VALIDATION_SEED = 10_000  # seeds VALIDATION_SEED + i, disjoint from demonstration seeds
REPLAY_SEED = 20_000


@dataclass
class ValidationConfig:
    task: str
    episodes: int = 50
    replays: int = 10


def validate_task(cfg: ValidationConfig, progress: bool = True) -> dict[str, Any]:
    env = BimanualEnv(cfg.task)
    home = env.arm.home.numpy()
    results: dict[str, list[tuple[bool, float]]] = {"compatible": [], "incompatible": [], "idle": []}
    seeds = [VALIDATION_SEED + i for i in range(cfg.episodes)]
    try:
        with tqdm(
            total=3 * cfg.episodes + 2 * cfg.replays, disable=not progress, desc=f"validate {cfg.task}"
        ) as bar:
            for name in results:
                for seed in seeds:
                    policy = (
                        (lambda obs: home)
                        if name == "idle"
                        else make_expert(cfg.task, posture=name, seed=seed)
                    )
                    rec = run_episode(env, policy, seed)
                    results[name].append((rec.success, rec.mean_tci))
                    bar.update(1)
            recorded, replayed = [], []
            for i in range(cfg.replays):
                seed = REPLAY_SEED + i
                rec = run_episode(env, make_expert(cfg.task, posture="compatible", seed=seed), seed)
                bar.update(1)
                recorded.append(rec.success)
                replayed.append(replay_actions(env, rec.action, seed))
                bar.update(1)
    finally:
        env.close()
    rate = {k: float(np.mean([s for s, _ in v])) for k, v in results.items()}
    tci = {k: float(np.mean([t for _, t in v])) for k, v in results.items()}
    rec_rate = float(np.mean(recorded))
    rep_rate = float(np.mean([s for s, _ in replayed]))
    tci["replay"] = float(np.mean([t for _, t in replayed]))
    return {
        "task": cfg.task,
        "episodes": cfg.episodes,
        **rate,
        "replay": rep_rate,
        "replay_recorded": rec_rate,
        "replay_agreement": float(np.mean([r == s for r, (s, _) in zip(recorded, replayed, strict=True)])),
        "tci": tci,
    }
