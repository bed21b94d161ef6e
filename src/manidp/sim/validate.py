"""Task validity: does posture decide success? (DESIGN, "The simulation benchmark")

On fixed seeds: the expert with a task-compatible posture, with an incompatible one (same plan
otherwise), a do-nothing policy (holds the start posture), a random walk of the setpoints from the
start posture, and an open-loop replay of recorded compatible-expert demonstrations from their own
seeds. Reports success rates in [0, 1] and the mean capacity TCI of each.

With `ValidationConfig.mechanism` it also proves the mechanism:
- `posture_sweep`: the expert's success rate and mean capacity TCI at postures s = 0, 0.1, ..., 1
  (`sweep_postures`; `sweep_seeds` seeds each, the same seeds in every bin);
- `capacity_rescue`: the incompatible expert on the validation seeds with the limit the task
  declares decisive (`TaskInfo.limit`: torque or speed) raised `rescue_scale`-fold;
- `demand`: the task's declared directions, kinds and demands, and the peak joint torques [N m]
  and speeds [rad/s] that both experts reach (per joint: the mean over episodes of each episode's
  peak, and the largest), against the joints' limits.
Episodes run in `workers` processes; each episode is a pure function of its seed, so the results
do not depend on the number of workers.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from manidp.errors import InvalidInputError
from manidp.robot.aloha import ARM_JOINTS, SIDES
from manidp.sim.env import BimanualEnv
from manidp.sim.experts import make_expert
from manidp.sim.rollout import Policy, replay_actions, run_episode
from manidp.sim.tasks import TASKS

VALIDATION_SEED = 10_000  # seeds VALIDATION_SEED + i, disjoint from demonstration seeds
REPLAY_SEED = 20_000
RANDOM_WALK_STEP = 0.05  # rad (and gripper opening) per control step, standard deviation
SWEEP_POSTURES = tuple(round(0.1 * i, 1) for i in range(11))
SATURATED = 0.99  # a joint whose peak torque / speed reaches this fraction of its limit is at it


@dataclass
class ValidationConfig:
    task: str
    episodes: int = 50
    replays: int = 10
    mechanism: bool = False  # also run posture_sweep, capacity_rescue and demand
    sweep_seeds: int = 10
    sweep_postures: tuple[float, ...] = SWEEP_POSTURES
    rescue_scale: float = 10.0
    workers: int = 1


class HoldStart:
    """Do nothing: hold the start posture (the first observation's qpos) all episode."""

    def __init__(self) -> None:
        self._q: np.ndarray | None = None

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        if self._q is None:
            self._q = obs["qpos"].copy()
        return self._q.copy()


class RandomWalk:
    """A random walk of the 14 setpoints from the start posture (the first observation's qpos): each
    control step adds independent normal steps of `step` (rad for joints, opening for grippers),
    and the walk is kept inside the action space (joint ranges, grippers in [0, 1])."""

    def __init__(self, low: np.ndarray, high: np.ndarray, seed: int, step: float = RANDOM_WALK_STEP) -> None:
        self.low, self.high, self.step = np.asarray(low), np.asarray(high), step
        self.rng = np.random.default_rng([seed, 4243])
        self._q: np.ndarray | None = None

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        q = obs["qpos"] if self._q is None else self._q
        self._q = np.clip(q + self.rng.normal(0.0, self.step, q.shape), self.low, self.high)
        return self._q.copy()


# ------------------------------------------------------------------ episodes as jobs
# a job: (kind, seed, posture, scale_name, scale); kind in expert / idle / random_walk / replay
Job = tuple[str, int, Any, str, float]
_ENVS: dict[tuple[str, str, float], BimanualEnv] = {}


def _env(task: str, scale_name: str, scale: float) -> BimanualEnv:
    key = (task, scale_name, scale)
    if key not in _ENVS:
        kwargs = {"torque_scale": scale} if scale_name == "torque" else {"speed_scale": scale}
        env = BimanualEnv(task, **kwargs)
        env.record_peaks = True
        _ENVS[key] = env
    return _ENVS[key]


def _close_envs() -> None:
    while _ENVS:
        _ENVS.popitem()[1].close()


def _run_job(task: str, job: Job) -> dict[str, Any]:
    kind, seed, posture, scale_name, scale = job
    env = _env(task, scale_name, scale)
    if kind == "replay":
        rec = run_episode(env, make_expert(task, posture="compatible", seed=seed), seed)
        success, tci = replay_actions(env, rec.action, seed)
        return {"success": success, "tci": tci, "recorded": rec.success}
    policy: Policy
    if kind == "expert":
        policy = make_expert(task, posture=posture, seed=seed)
    elif kind == "idle":
        policy = HoldStart()
    elif kind == "random_walk":
        policy = RandomWalk(env.action_space.low, env.action_space.high, seed)
    else:
        raise InvalidInputError(f"unknown validation job kind {kind!r}")
    rec = run_episode(env, policy, seed)
    peaks = env.peaks()
    return {
        "success": rec.success,
        "tci": rec.mean_tci,
        "peak_torque": peaks["torque"].tolist(),
        "peak_speed": peaks["speed"].tolist(),
    }


def _init_worker(task: str, task_class: type) -> None:
    """A fresh (spawned) worker process: one thread, and the task known by name even when it was
    registered in `TASKS` at run time (as tests do)."""
    torch.set_num_threads(1)
    TASKS.setdefault(task, task_class)


def _run_chunk(task: str, jobs: list[tuple[int, Job]]) -> list[tuple[int, dict[str, Any]]]:
    """In a worker process: its environments live as long as the process (no renderer to free)."""
    return [(i, _run_job(task, job)) for i, job in jobs]


def _run_all(task: str, jobs: list[Job], workers: int, progress: bool) -> list[dict[str, Any]]:
    """Results of `jobs` in order, run in `workers` processes (in this one for workers <= 1)."""
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    indexed = list(enumerate(jobs))
    with tqdm(total=len(jobs), disable=not progress, desc=f"validate {task}") as bar:
        if workers <= 1:
            try:
                for i, job in indexed:
                    results[i] = _run_job(task, job)
                    bar.update(1)
            finally:
                _close_envs()
        else:
            size = max(1, min(10, len(jobs) // (4 * workers)))
            chunks = [indexed[k : k + size] for k in range(0, len(indexed), size)]
            # spawned, not forked: a fork of a process whose OpenMP threads ran (torch) can hang
            ctx = multiprocessing.get_context("spawn")
            init = (task, TASKS[task])
            with ProcessPoolExecutor(
                workers, mp_context=ctx, initializer=_init_worker, initargs=init
            ) as pool:
                for future in as_completed([pool.submit(_run_chunk, task, c) for c in chunks]):
                    for i, result in future.result():
                        results[i] = result
                        bar.update(1)
    return results  # type: ignore[return-value]


# ------------------------------------------------------------------ report
def _rate(rs: list[dict[str, Any]], key: str = "success") -> float:
    return float(np.mean([r[key] for r in rs]))


def _demand_of(rs: list[dict[str, Any]], torque_limits: np.ndarray, speed_limits: np.ndarray) -> dict:
    torque, speed = np.array([r["peak_torque"] for r in rs]), np.array([r["peak_speed"] for r in rs])
    names = _joint_names()
    out: dict[str, Any] = {}
    for key, peaks, limits in (("torque", torque, torque_limits), ("speed", speed, speed_limits)):
        mean = peaks.mean(axis=0)
        out[f"peak_{key}_mean"] = mean.tolist()
        out[f"peak_{key}_max"] = peaks.max(axis=0).tolist()
        out[f"peak_{key}_fraction_of_limit"] = (mean / limits).tolist()
        out[f"{key}_saturated_joints"] = [
            n for n, f in zip(names, mean / limits, strict=True) if f >= SATURATED
        ]
    return out


def _joint_names() -> list[str]:
    return [f"{side}/{joint}" for side in SIDES for joint in ARM_JOINTS]


def validate_task(cfg: ValidationConfig, progress: bool = True) -> dict[str, Any]:
    """Run the validation (and with `cfg.mechanism` the mechanism checks); a JSON-ready report."""
    if cfg.task not in TASKS:
        raise InvalidInputError(f"unknown task {cfg.task!r}; expected one of {sorted(TASKS)}")
    for name in ("episodes", "replays", "sweep_seeds"):
        if getattr(cfg, name) < 1:
            raise InvalidInputError(f"{name} must be at least 1, got {getattr(cfg, name)}")
    if not all(0.0 <= p <= 1.0 for p in cfg.sweep_postures) or not cfg.sweep_postures:
        raise InvalidInputError(f"sweep_postures must be values in [0, 1], got {cfg.sweep_postures}")
    if not (np.isfinite(cfg.rescue_scale) and cfg.rescue_scale > 0):
        raise InvalidInputError(f"rescue_scale must be a finite number > 0, got {cfg.rescue_scale}")
    info = TASKS[cfg.task].info
    seeds = [VALIDATION_SEED + i for i in range(cfg.episodes)]
    plain = ("torque", 1.0)
    groups: dict[str, list[Job]] = {
        "compatible": [("expert", s, "compatible", *plain) for s in seeds],
        "incompatible": [("expert", s, "incompatible", *plain) for s in seeds],
        "idle": [("idle", s, None, *plain) for s in seeds],
        "random_walk": [("random_walk", s, None, *plain) for s in seeds],
        "replay": [("replay", REPLAY_SEED + i, None, *plain) for i in range(cfg.replays)],
    }
    if cfg.mechanism:
        sweep_seeds = [VALIDATION_SEED + i for i in range(cfg.sweep_seeds)]
        for p in cfg.sweep_postures:
            groups[f"sweep_{p}"] = [("expert", s, float(p), *plain) for s in sweep_seeds]
        groups["rescue"] = [("expert", s, "incompatible", info.limit, cfg.rescue_scale) for s in seeds]
    flat = [job for jobs in groups.values() for job in jobs]
    done = iter(_run_all(cfg.task, flat, cfg.workers, progress))
    res = {name: [next(done) for _ in jobs] for name, jobs in groups.items()}
    policies = ("compatible", "incompatible", "idle", "random_walk")
    replayed = res["replay"]
    report: dict[str, Any] = {
        "task": cfg.task,
        "episodes": cfg.episodes,
        **{k: _rate(res[k]) for k in policies},
        "replay": _rate(replayed),
        "replay_recorded": _rate(replayed, "recorded"),
        "replay_agreement": float(np.mean([r["success"] == r["recorded"] for r in replayed])),
        "tci": {**{k: _rate(res[k], "tci") for k in policies}, "replay": _rate(replayed, "tci")},
    }
    if cfg.mechanism:
        report["posture_sweep"] = {
            "postures": list(cfg.sweep_postures),
            "seeds": cfg.sweep_seeds,
            "success": [_rate(res[f"sweep_{p}"]) for p in cfg.sweep_postures],
            "tci": [_rate(res[f"sweep_{p}"], "tci") for p in cfg.sweep_postures],
        }
        report["capacity_rescue"] = {
            "limit": info.limit,
            "scale": cfg.rescue_scale,
            "episodes": cfg.episodes,
            "success": _rate(res["rescue"]),
            "tci": _rate(res["rescue"], "tci"),
        }
        env = BimanualEnv(cfg.task)
        try:
            torque_limits, speed_limits = env.torque_limits, env.speed_limits
        finally:
            env.close()
        report["demand"] = {
            "limit": info.limit,
            "directions": [list(d) for d in info.directions],
            "kinds": list(info.kinds),
            "demands": list(info.demands),
            "joints": _joint_names(),
            "torque_limits": torque_limits.tolist(),
            "speed_limits": speed_limits.tolist(),
            **{k: _demand_of(res[k], torque_limits, speed_limits) for k in ("compatible", "incompatible")},
        }
    return report
