"""Task validity on unseen seeds: does the task need feedback, and does posture decide success
through a margin? (DESIGN, "The simulation benchmark")

Every episode is a pure function of its seed, on seeds no one tuned the tasks on:
- the expert with a task-compatible posture, with an incompatible one (same plan otherwise), a
  do-nothing policy (holds the start posture) and a random walk of the setpoints
  (`VALIDATION_SEED` + i);
- `replays` compatible demonstrations recorded on `REPLAY_SEED` + i, each replayed open loop
  on its own seed (`determinism`: it must reproduce the recording) and on `other_seeds` other seeds
  each (`replay_other_seeds`: the task needs feedback when this fails), and the per-step mean of
  the demonstrations (each padded with its last action) replayed on `mean_episodes` seeds
  (`replay_mean`);
- `mixed` demonstrations with the posture drawn uniformly in [0, 1] (`manidp.sim.demos`), of which
  the successful ones are kept as a dataset would keep them (`mixed`: the kept postures' spread and
  the share in the less compatible half, s > 0.5), and the spread of the demonstrations' joint
  targets and lengths (`spread`);
- the success grid over posture x hidden demand (`grid`: the expert at postures `grid_postures`,
  with the difficulty set to `grid_levels` fractions of its range, `grid_seeds` seeds per cell);
  its mean over the demand levels is the posture sweep (`posture_sweep`).
With `ValidationConfig.mechanism` it also proves the mechanism:
- `capacity_rescue`: the incompatible expert with the limit the task declares decisive
  (`TaskInfo.limit`: torque or speed) raised `rescue_scale`-fold;
- `demand`: the task's declared directions, kinds and demands, and the peak joint torques [N m]
  and speeds [rad/s] that both experts reach, against the joints' limits.
`criteria` states each validity line, its threshold and whether it holds; `valid` is their
conjunction, each rate with its 95 % Wilson interval. Episodes run in `workers` processes; the
results do not depend on their number. `seed_offset` moves every seed base by whole blocks of
`SEED_BLOCK`: a task fixed after its validation is revalidated on seeds no one has seen.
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
from manidp.sim.demos import posture_for_seed
from manidp.sim.env import BimanualEnv
from manidp.sim.experts import make_expert
from manidp.sim.rollout import Policy, replay_actions, run_episode
from manidp.sim.tasks import TASKS
from manidp.utils.stats import wilson_interval

VALIDATION_SEED = 10_000  # seeds VALIDATION_SEED + i, disjoint from demonstration seeds
REPLAY_SEED = 20_000  # the recorded demonstrations replayed
OTHER_SEED = 21_000  # the seeds they are replayed on (and their mean)
MIXED_SEED = 22_000  # mixed-posture demonstrations
GRID_SEED = 23_000  # the posture x demand grid
SEED_BLOCK = 100_000  # `seed_offset` moves all the bases by whole blocks, so the sets never overlap
RANDOM_WALK_STEP = 0.05  # rad (and gripper opening) per control step, standard deviation
GRID_POSTURES = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
GRID_LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)  # fractions of the difficulty range, easy .. hard
SATURATED = 0.99  # a joint whose peak torque / speed reaches this fraction of its limit is at it
# DESIGN's validity lines: (report key, "min" or "max", threshold)
CRITERIA = (
    ("compatible", "min", 0.9),
    ("incompatible", "max", 0.5),
    ("idle", "max", 0.0),
    ("random_walk", "max", 0.0),
    ("determinism", "min", 1.0),
    ("replay_other_seeds", "max", 0.2),
    ("replay_mean", "max", 0.2),
    ("kept_posture_std", "min", 0.2),
    ("kept_less_compatible", "min", 0.2),
    ("capacity_rescue", "min", 0.9),
)


@dataclass
class ValidationConfig:
    task: str
    episodes: int = 50
    replays: int = 10
    other_seeds: int = 2
    mean_episodes: int = 20
    mixed: int = 50
    grid_seeds: int = 2
    grid_postures: tuple[float, ...] = GRID_POSTURES
    grid_levels: tuple[float, ...] = GRID_LEVELS
    mechanism: bool = False  # also run capacity_rescue and demand
    rescue_scale: float = 10.0
    workers: int = 1
    # added to every seed base: a fresh, disjoint set of seeds for a task revalidated after a fix
    # (the fix was made after seeing the base seeds' results, so they are no longer unseen)
    seed_offset: int = 0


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
# a job: {"kind", "seed", "posture", "scale_name", "scale", "difficulty", "actions"}; kind in
# expert / demo / idle / random_walk / replay
Job = dict[str, Any]
_ENVS: dict[tuple[str, str, float], BimanualEnv] = {}


def _job(
    kind: str, seed: int, posture: Any = None, scale: tuple[str, float] = ("torque", 1.0), **extra
) -> Job:
    return {
        "kind": kind,
        "seed": seed,
        "posture": posture,
        "scale_name": scale[0],
        "scale": scale[1],
        **extra,
    }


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
    kind, seed = job["kind"], job["seed"]
    env = _env(task, job["scale_name"], job["scale"])
    if kind == "replay":
        success, tci = replay_actions(env, np.asarray(job["actions"]), seed)
        return {"success": success, "tci": tci}
    policy: Policy
    options = None
    if kind in ("expert", "demo"):
        posture = posture_for_seed(seed) if job["posture"] == "mixed" else job["posture"]
        policy = make_expert(task, posture=posture, seed=seed)
        if job.get("difficulty") is not None:
            options = {"difficulty": job["difficulty"]}
    elif kind == "idle":
        policy = HoldStart()
    elif kind == "random_walk":
        policy = RandomWalk(env.action_space.low, env.action_space.high, seed)
    else:
        raise InvalidInputError(f"unknown validation job kind {kind!r}")
    rec = run_episode(env, policy, seed, until_done=kind == "demo", options=options)
    peaks = env.peaks()
    out = {
        "success": rec.success,
        "tci": rec.mean_tci,
        "peak_torque": peaks["torque"].tolist(),
        "peak_speed": peaks["speed"].tolist(),
    }
    if kind == "demo":
        out.update(actions=rec.action.tolist(), posture=float(policy.s), steps=len(rec.action))
    return out


def _init_worker(task: str, task_class: type) -> None:
    """A fresh (spawned) worker process: one thread, and the task known by name even when it was
    registered in `TASKS` at run time (as tests do)."""
    torch.set_num_threads(1)
    TASKS.setdefault(task, task_class)


def _run_chunk(task: str, jobs: list[tuple[int, Job]]) -> list[tuple[int, dict[str, Any]]]:
    """In a worker process: its environments live as long as the process (no renderer to free)."""
    return [(i, _run_job(task, job)) for i, job in jobs]


def _run_all(
    task: str, jobs: list[Job], workers: int, progress: bool, stage: str = ""
) -> list[dict[str, Any]]:
    """Results of `jobs` in order, run in `workers` processes (in this one for workers <= 1)."""
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    indexed = list(enumerate(jobs))
    with tqdm(total=len(jobs), disable=not progress, desc=f"validate {task}{stage}") as bar:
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


def _spread(demos: list[dict[str, Any]]) -> dict[str, Any]:
    """Spread of demonstrations: the std across demonstrations of the joint targets (rad, the 12
    arm joints), per step over the steps all of them reach, averaged; and of their lengths."""
    if not demos:
        return {"demonstrations": 0}
    lengths = np.array([d["steps"] for d in demos])
    shortest = int(lengths.min())
    arms = np.array([np.asarray(d["actions"])[:shortest][:, np.r_[0:6, 7:13]] for d in demos])
    per_step = arms.std(axis=0) if len(demos) > 1 else np.zeros(arms.shape[1:])
    return {
        "demonstrations": len(demos),
        "joint_target_std_rad": float(per_step.mean()),
        "joint_target_std_rad_max": float(per_step.max()),
        "length_mean": float(lengths.mean()),
        "length_std": float(lengths.std()),
        "length_min": int(lengths.min()),
        "length_max": int(lengths.max()),
    }


def _mean_actions(demos: list[dict[str, Any]]) -> np.ndarray:
    """(T, 14) per-step mean of the demonstrations' actions, each padded with its last action to
    the longest length T."""
    longest = max(d["steps"] for d in demos)
    padded = []
    for d in demos:
        a = np.asarray(d["actions"])
        padded.append(np.concatenate([a, np.repeat(a[-1:], longest - len(a), axis=0)]))
    return np.mean(padded, axis=0)


def _criteria(report: dict[str, Any]) -> dict[str, dict[str, Any]]:
    values = {
        "compatible": report["compatible"],
        "incompatible": report["incompatible"],
        "idle": report["idle"],
        "random_walk": report["random_walk"],
        "determinism": report["determinism"]["agreement"],
        "replay_other_seeds": report["replay_other_seeds"]["success"],
        "replay_mean": report["replay_mean"]["success"],
        "kept_posture_std": report["mixed"]["kept_posture_std"],
        "kept_less_compatible": report["mixed"]["kept_less_compatible"],
    }
    if "capacity_rescue" in report:
        values["capacity_rescue"] = report["capacity_rescue"]["success"]
    out = {}
    for key, bound, threshold in CRITERIA:
        if key not in values:
            continue
        value = values[key]
        ok = value is not None and (value >= threshold if bound == "min" else value <= threshold)
        out[key] = {"value": value, bound: threshold, "holds": bool(ok)}
        trials = _trials(report, key)
        if trials and value is not None:
            ci = wilson_interval(round(value * trials), trials)
            out[key].update(trials=trials, interval=[ci.low, ci.high])
    return out


def _trials(report: dict[str, Any], key: str) -> int | None:
    """The number of episodes behind the rate `key` of a report (None for a spread, not a rate)."""
    if key in ("compatible", "incompatible", "idle", "random_walk", "capacity_rescue"):
        return int(report["episodes"])
    if key == "determinism":
        return int(report["determinism"]["replays"])
    if key in ("replay_other_seeds", "replay_mean"):
        return int(report[key]["episodes"])
    if key == "kept_less_compatible":
        return int(report["mixed"]["kept"]) or None
    return None


def _rate_cell(report: dict[str, Any], key: str, value: float) -> str:
    """`rate (low-high)`: the rate and its 95 % Wilson interval over the report's episodes."""
    trials = _trials(report, key)
    if not trials:
        return f"{value:.2f}"
    ci = wilson_interval(round(value * trials), trials)
    return f"{value:.2f} ({ci.low:.2f}-{ci.high:.2f})"


def validate_task(cfg: ValidationConfig, progress: bool = True) -> dict[str, Any]:
    """Run the validation (and with `cfg.mechanism` the mechanism checks); a JSON-ready report."""
    if cfg.task not in TASKS:
        raise InvalidInputError(f"unknown task {cfg.task!r}; expected one of {sorted(TASKS)}")
    for name in ("episodes", "replays", "other_seeds", "mean_episodes", "mixed", "grid_seeds"):
        if getattr(cfg, name) < 1:
            raise InvalidInputError(f"{name} must be at least 1, got {getattr(cfg, name)}")
    for name in ("grid_postures", "grid_levels"):
        values = getattr(cfg, name)
        if not values or not all(0.0 <= p <= 1.0 for p in values):
            raise InvalidInputError(f"{name} must be values in [0, 1], got {values}")
    if not (isinstance(cfg.seed_offset, int) and cfg.seed_offset >= 0 and cfg.seed_offset % SEED_BLOCK == 0):
        raise InvalidInputError(
            f"seed_offset must be a non-negative multiple of {SEED_BLOCK}, got {cfg.seed_offset!r}"
        )
    if not (np.isfinite(cfg.rescue_scale) and cfg.rescue_scale > 0):
        raise InvalidInputError(f"rescue_scale must be a finite number > 0, got {cfg.rescue_scale}")
    info = TASKS[cfg.task].info
    low, high = info.difficulty
    levels = [low + f * (high - low) for f in cfg.grid_levels]
    off = cfg.seed_offset
    validation_seed, replay_seed, other_seed, mixed_seed, grid_seed = (
        base + off for base in (VALIDATION_SEED, REPLAY_SEED, OTHER_SEED, MIXED_SEED, GRID_SEED)
    )
    seeds = [validation_seed + i for i in range(cfg.episodes)]
    groups: dict[str, list[Job]] = {
        "compatible": [_job("expert", s, "compatible") for s in seeds],
        "incompatible": [_job("expert", s, "incompatible") for s in seeds],
        "idle": [_job("idle", s) for s in seeds],
        "random_walk": [_job("random_walk", s) for s in seeds],
        "recorded": [_job("demo", replay_seed + i, "compatible") for i in range(cfg.replays)],
        "mixed": [_job("demo", mixed_seed + i, "mixed") for i in range(cfg.mixed)],
    }
    grid_seeds = [grid_seed + i for i in range(cfg.grid_seeds)]
    for p in cfg.grid_postures:
        for d in levels:
            groups[f"grid_{p}_{d}"] = [_job("expert", s, float(p), difficulty=d) for s in grid_seeds]
    if cfg.mechanism:
        groups["rescue"] = [_job("expert", s, "incompatible", (info.limit, cfg.rescue_scale)) for s in seeds]
    res = _run_groups(cfg, groups, progress, "")
    recorded = res["recorded"]
    other = [other_seed + i for i in range(cfg.replays * cfg.other_seeds)]
    mean = _mean_actions(recorded)
    replays: dict[str, list[Job]] = {
        "own": [_job("replay", replay_seed + i, actions=d["actions"]) for i, d in enumerate(recorded)],
        "other": [
            _job("replay", other[i * cfg.other_seeds + k], actions=d["actions"])
            for i, d in enumerate(recorded)
            for k in range(cfg.other_seeds)
        ],
        "mean": [
            _job("replay", s, actions=mean.tolist())
            for s in [other_seed + 500 + i for i in range(cfg.mean_episodes)]
        ],
    }
    rep = _run_groups(cfg, replays, progress, " (replays)")
    kept = [d for d in res["mixed"] if d["success"]]
    kept_s = np.array([d["posture"] for d in kept])
    policies = ("compatible", "incompatible", "idle", "random_walk")
    report: dict[str, Any] = {
        "task": cfg.task,
        "version": "v1",
        "episodes": cfg.episodes,
        "seed_offset": off,
        "seeds": {
            "experts": [seeds[0], seeds[-1]],
            "recorded": [replay_seed, replay_seed + cfg.replays - 1],
            "replayed_on": [other_seed, other_seed + len(other) - 1],
            "mean_replayed_on": [other_seed + 500, other_seed + 500 + cfg.mean_episodes - 1],
            "mixed": [mixed_seed, mixed_seed + cfg.mixed - 1],
            "grid": [grid_seeds[0], grid_seeds[-1]],
        },
        **{k: _rate(res[k]) for k in policies},
        "tci": {k: _rate(res[k], "tci") for k in policies},
        "determinism": {
            "replays": cfg.replays,
            "recorded_success": _rate(recorded),
            "agreement": float(
                np.mean([r["success"] == d["success"] for r, d in zip(rep["own"], recorded, strict=True)])
            ),
        },
        "replay_other_seeds": {
            "episodes": len(rep["other"]),
            "success": _rate(rep["other"]),
            "recorded_success": _rate(recorded),
        },
        "replay_mean": {
            "episodes": len(rep["mean"]),
            "demonstrations": len(recorded),
            "success": _rate(rep["mean"]),
        },
        "mixed": {
            "episodes": cfg.mixed,
            "kept": len(kept),
            "posture_std_all": float(np.std([d["posture"] for d in res["mixed"]])),
            "kept_posture_std": float(kept_s.std()) if len(kept) else None,
            "kept_less_compatible": float(np.mean(kept_s > 0.5)) if len(kept) else None,
            "kept_postures": sorted(round(float(x), 3) for x in kept_s),
            "success_by_posture_half": [
                _rate([d for d in res["mixed"] if d["posture"] <= 0.5] or [{"success": 0}]),
                _rate([d for d in res["mixed"] if d["posture"] > 0.5] or [{"success": 0}]),
            ],
        },
        "spread": {"compatible": _spread(recorded), "mixed_kept": _spread(kept)},
        "grid": {
            "postures": list(cfg.grid_postures),
            "levels": list(cfg.grid_levels),
            "difficulty": levels,
            "difficulty_name": info.difficulty_name,
            "seeds": cfg.grid_seeds,
            "success": [[_rate(res[f"grid_{p}_{d}"]) for d in levels] for p in cfg.grid_postures],
        },
    }
    report["posture_sweep"] = {
        "postures": list(cfg.grid_postures),
        "seeds": cfg.grid_seeds * len(levels),
        "success": [float(np.mean(row)) for row in report["grid"]["success"]],
        "tci": [
            float(np.mean([_rate(res[f"grid_{p}_{d}"], "tci") for d in levels])) for p in cfg.grid_postures
        ],
    }
    if cfg.mechanism:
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
    report["criteria"] = _criteria(report)
    report["valid"] = all(c["holds"] for c in report["criteria"].values())
    return report


def _run_groups(
    cfg: ValidationConfig, groups: dict[str, list[Job]], progress: bool, stage: str
) -> dict[str, list[dict[str, Any]]]:
    flat = [job for jobs in groups.values() for job in jobs]
    done = iter(_run_all(cfg.task, flat, cfg.workers, progress, stage))
    return {name: [next(done) for _ in jobs] for name, jobs in groups.items()}


def validity_table(reports: list[dict[str, Any]]) -> str:
    """A markdown table of validation reports, one row per task: every validity line's value
    (rates of the episodes run, with their 95 % Wilson intervals), the demonstrations' spread, and
    whether the task is valid (on the rates themselves, as DESIGN's lines are stated)."""
    head = (
        "| task | compatible | incompatible | idle | random walk | rescue x10 | own-seed replay "
        "(determinism) | replay on other seeds | per-step mean | kept mixed: posture std | "
        "kept: s > 0.5 | joint-target spread [rad] | length [steps] | valid |"
    )
    rows = [head, "|" + "---|" * 14]
    for r in reports:
        rescue = r.get("capacity_rescue", {}).get("success")
        mixed, spread = r["mixed"], r["spread"]["mixed_kept"]
        failed = [k for k, c in r["criteria"].items() if not c["holds"]]
        cells = [
            r["task"] + (f" (seeds +{r['seed_offset']})" if r.get("seed_offset") else ""),
            _rate_cell(r, "compatible", r["compatible"]),
            _rate_cell(r, "incompatible", r["incompatible"]),
            _rate_cell(r, "idle", r["idle"]),
            _rate_cell(r, "random_walk", r["random_walk"]),
            "-" if rescue is None else _rate_cell(r, "capacity_rescue", rescue),
            f"{r['determinism']['agreement']:.2f}",
            _rate_cell(r, "replay_other_seeds", r["replay_other_seeds"]["success"])
            + f" of {r['replay_other_seeds']['episodes']}",
            _rate_cell(r, "replay_mean", r["replay_mean"]["success"]),
            "-" if mixed["kept_posture_std"] is None else f"{mixed['kept_posture_std']:.2f}",
            "-"
            if mixed["kept_less_compatible"] is None
            else f"{mixed['kept_less_compatible']:.2f} ({mixed['kept']} kept of {mixed['episodes']})",
            f"{spread['joint_target_std_rad']:.3f}" if spread.get("demonstrations") else "-",
            f"{spread['length_mean']:.0f} ± {spread['length_std']:.0f}"
            if spread.get("demonstrations")
            else "-",
            "yes" if r["valid"] else "no: " + ", ".join(failed),
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"
