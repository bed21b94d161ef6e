"""Closed-loop evaluation of any policy on a simulated task over fixed seeds (`manidp eval`).

A policy is any object with `reset()` and `select_action(obs, generator=None) -> (14,)` absolute
joint targets (the environment's action layout); optional attributes: `name` (a label, else the
class name) and `profile`, an `SPDGMM` of the task's BME over time in seconds (or None).
Policies are built by a factory `make_policy()` so that worker processes build their own. In a
worker the factory runs before the environment is built, so it may register a custom task in
`manidp.sim.tasks.TASKS`.

Episode i uses the environment seed `seed_base + i` and a `torch.Generator` seeded from that seed
and `sampling_seed`, passed to every `select_action` call: a run is reproducible, and each
episode's result does not depend on the order in which episodes run (nor on the number of
workers), as long as the policy draws its randomness from that generator and `reset()` clears
its state.

Outputs in `cfg.out`:
- `episodes.jsonl`: one JSON line per episode, appended (and flushed) as each one finishes:
  seed, success, tci (mean over steps), bme_distance (mean over steps of the squared
  affine-invariant distance between the environment's BME and the profile's GMR mean at
  t = step / fps; null without a profile), difficulty, steps, wall_s, and the task figures of
  `manidp.eval.task_metrics` (push_steps, capacity_margin, capacity_margin_min, tci_normalized:
  over the steps where the task pushes; bme_final, bme_desired: Mandel vectors of the last step's
  BME and the profile's mean there, for Fig. 6). A rerun skips the seeds
  already there (resume); `eval_config.json` records what the lines were computed with, and a
  rerun with another task, seeds, sampling seed, policy (its name and `policy_source`: another
  folder or profile of the same name) or observation cameras is refused.
- `summary.json` (atomic): MSR, TCI and bme_distance mean / std (over episodes, ddof 0),
  MRA = mean over episodes of exp(-bme_distance), capacity_margin and tci_normalized mean / std
  (over the episodes that pushed; their count), the task, the policy, the seeds.
- `videos/episode_<seed>.mp4` for the first `cfg.video` episodes (only when they run).
- `summary.png`: each episode's TCI (and bme_distance) against its hidden difficulty, coloured
  by success.

The BME of step k is the observation before action k (k = 0 .. T-1, the recorded episode), so
its time is k / fps with fps = 10 (the control rate).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import pickle
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from time import perf_counter
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from manidp.errors import FileFormatError, InvalidInputError, ManidpError, ShapeError
from manidp.eval.task_metrics import PUSH_EFFORT, EffortProbe, episode_task_metrics
from manidp.policies.safety import ActionSafety, SafetyLimits
from manidp.sim.env import CONTROL_DT, BimanualEnv
from manidp.sim.rollout import run_episode
from manidp.sim.scene import CAMERAS
from manidp.sim.tasks import TASKS
from manidp.spd.riemann import distance_sq
from manidp.utils.io import prepare_output_dir, read_json, rewrite_lines, write_json_atomic
from manidp.utils.process import die_with_parent

EVAL_SEED = 30_000
"""Episode i is seeded EVAL_SEED + i: disjoint from demonstrations (0 ...), validation (10 000 ...)
and replay checks (20 000 ...)."""
FPS = round(1.0 / CONTROL_DT)
EPISODES_FILE = "episodes.jsonl"
CONFIG_FILE = "eval_config.json"
SUMMARY_FILE = "summary.json"
CONFIG_FORMAT = "manidp.eval.policy_eval"
RECORD_KEYS = ("seed", "success", "tci", "bme_distance", "difficulty", "steps", "wall_s")
"""The keys every record has; records written since the task figures also carry TASK_KEYS."""
TASK_KEYS = (
    "push_steps",
    "capacity_margin",
    "capacity_margin_min",
    "tci_normalized",
    "bme_final",
    "bme_desired",
)


@dataclass
class EvalConfig:
    """What to evaluate and where.

    task: a name in `manidp.sim.tasks.TASKS`. episodes: seeds seed_base .. seed_base + episodes - 1.
    workers: processes (spawned; each builds its own policy and environment; 1 = in this process).
    video: record the first `video` episodes with `camera` (0 = none). cameras / image_size:
    cameras in the policy's observations (for image policies; also the video frame size).
    sampling_seed: mixed with each episode's seed to seed the policy's torch.Generator.
    label: the policy's name in the outputs (default: its `name` attribute, else its class name);
    name variants of one policy apart (e.g. guidance scales) so that their folders are not mixed.
    push_effort: the effort from which a step counts as pushing (`manidp.eval.task_metrics`).
    safety: the robot's safety limits (`SafetyLimits.to_dict()`) applied to every action as on a
    real robot (`manidp serve`); each record then says on how many steps a limit changed the action.
    policy_source: what else identifies the policy (e.g. fingerprints of its files and profile, as
    `manidp eval` records): a resumed run must match it, so two policies of one name never share
    a folder.
    """

    task: str
    episodes: int = 50
    out: Path = Path("runs/eval")
    seed_base: int = EVAL_SEED
    workers: int = 1
    video: int = 0
    camera: str = "angle"
    cameras: tuple[str, ...] = ()
    image_size: tuple[int, int] = (240, 320)
    sampling_seed: int = 0
    plot: bool = True
    label: str | None = None
    policy_source: dict[str, Any] | None = None
    push_effort: float = PUSH_EFFORT
    safety: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        self.cameras = tuple(self.cameras)
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))

    @property
    def seeds(self) -> list[int]:
        """The environment seeds of the episodes, in order."""
        return [self.seed_base + i for i in range(max(self.episodes, 0))]

    def check(self) -> None:
        if self.task not in TASKS:
            raise InvalidInputError(f"unknown task {self.task!r}; expected one of {sorted(TASKS)}")
        for name in ("episodes", "workers"):
            if int(getattr(self, name)) < 1:
                raise InvalidInputError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.video < 0:
            raise InvalidInputError(f"video must be >= 0 (episodes to record), got {self.video}")
        bad = [c for c in (*self.cameras, *([self.camera] if self.video else [])) if c not in CAMERAS]
        if bad:
            raise InvalidInputError(f"unknown camera(s) {bad}; expected some of {list(CAMERAS)}")
        if min(self.image_size) < 1:
            raise InvalidInputError(f"image_size must be (height, width) > 0, got {self.image_size}")
        if not (math.isfinite(self.push_effort) and 0.0 <= self.push_effort <= 1.0):
            raise InvalidInputError(
                f"push_effort must be in [0, 1] (of a joint limit), got {self.push_effort}"
            )

    def identity(self, policy_name: str) -> dict[str, Any]:
        """What the records of a folder depend on; a resumed run must match it."""
        identity = {
            "format": CONFIG_FORMAT,
            "task": self.task,
            "episode_steps": TASKS[self.task].info.episode_steps,
            "seed_base": self.seed_base,
            "sampling_seed": self.sampling_seed,
            "policy": policy_name,
            "cameras": list(self.cameras),
            "image_size": list(self.image_size) if self.cameras else None,
            "policy_source": self.policy_source,
        }
        if self.push_effort != PUSH_EFFORT:  # only then, so folders written before it stay resumable
            identity["push_effort"] = self.push_effort
        if self.safety is not None:
            identity["safety"] = self.safety
        return identity


def policy_source(
    policy_dir: str | Path, profile: str | Path | None = None, guidance: str | None = None
) -> dict[str, str | None]:
    """What an evaluation's records depend on beyond the policy's name (`EvalConfig.policy_source`):
    fingerprints of the policy folder's files and of the profile file, and the guidance switch."""
    from manidp.utils.io import files_fingerprint

    files = sorted(p for p in Path(policy_dir).iterdir() if p.is_file() and not p.name.startswith("."))
    return {
        "policy_files_sha256": files_fingerprint(files),
        "profile_sha256": files_fingerprint([profile]) if profile is not None else None,
        "guidance": guidance,
    }


def episode_generator(seed: int, sampling_seed: int = 0) -> torch.Generator:
    """The torch.Generator handed to the policy in the episode of `seed`."""
    state = np.random.SeedSequence([seed, sampling_seed, 0x6D616E69]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def policy_name(policy: Any) -> str:
    return str(getattr(policy, "name", None) or type(policy).__name__)


def _check_policy(policy: Any) -> Any:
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
        self.policy, self.cfg = _check_policy(policy), cfg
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
        limited = {
            "safety_clipped_steps": 0,
            "safety_step_limited_steps": 0,
            "safety_qpos_outside_steps": 0,
            "safety_largest_change": 0.0,
        }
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


def _init_worker(make_policy: Callable[[], Any], cfg: EvalConfig) -> None:
    die_with_parent()  # a killed evaluation leaves no orphaned workers
    torch.set_num_threads(1)  # one core per worker
    _WORKER["runner"] = EpisodeRunner(make_policy(), cfg)


def _run_in_worker(seed: int, video: bool) -> dict[str, Any]:
    return _WORKER["runner"].run(seed, video)


# ------------------------------------------------------------------ files
def load_records(out: str | Path) -> list[dict[str, Any]]:
    """The records of `out/episodes.jsonl` (empty when there is none), in file order.

    A malformed last line (a run killed while writing it) is dropped from the file; a malformed
    line elsewhere raises FileFormatError."""
    path = Path(out) / EPISODES_FILE
    if not path.exists():
        return []
    try:
        lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    except UnicodeDecodeError as err:
        raise FileFormatError(f"{path} is not an episode-records file (not UTF-8 text: {err})") from err
    records = []
    for i, line in enumerate(lines):
        try:
            rec = json.loads(line)
            if not isinstance(rec, dict) or any(k not in rec for k in RECORD_KEYS) or not line.endswith("\n"):
                raise ValueError("incomplete record")
        except ValueError as err:
            if i == len(lines) - 1:
                rewrite_lines(path, lines[:-1])  # drop the torn last line (atomic)
                break
            raise FileFormatError(
                f"{path}, line {i + 1}, is not an episode record ({err}); expected JSON with keys "
                f"{list(RECORD_KEYS)}"
            ) from err
        records.append(rec)
    return records


def _check_folder(out: Path, identity: dict[str, Any], have_records: bool) -> None:
    path = out / CONFIG_FILE
    if not path.exists():
        if have_records:
            raise InvalidInputError(
                f"{out / EPISODES_FILE} exists but {path} does not, so its episodes cannot be checked "
                "against this evaluation; use another output folder"
            )
        write_json_atomic(path, identity)
        return
    stored = read_json(path, "evaluation config")
    diff = [k for k in identity if stored.get(k) != identity[k]]
    if diff:
        detail = "; ".join(_difference(k, stored.get(k), identity[k]) for k in diff)
        raise InvalidInputError(
            f"{out} holds an evaluation with another configuration ({detail}); refusing to mix them in "
            "one episodes.jsonl: use another output folder (or delete that one)"
        )


def _difference(key: str, there: Any, now: Any) -> str:
    """'key: A there, B now'; for two dicts only their differing entries (long hashes cut)."""
    if isinstance(there, dict) and isinstance(now, dict):
        cut = lambda v: v[:12] + "..." if isinstance(v, str) and len(v) > 16 else v  # noqa: E731
        subs = sorted(k for k in {*there, *now} if there.get(k) != now.get(k))
        return "; ".join(f"{key}.{k}: {cut(there.get(k))!r} there, {cut(now.get(k))!r} now" for k in subs)
    return f"{key}: {there!r} there, {now!r} now"


def _std(values: list[float]) -> float | None:
    return float(np.std(values)) if values else None


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _safety_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Where safety limits were applied (evaluations with `EvalConfig.safety`): episodes and steps."""
    if not rows or "safety_clipped_steps" not in rows[0]:
        return {}
    clipped = [int(r["safety_clipped_steps"]) for r in rows]
    stepped = [int(r["safety_step_limited_steps"]) for r in rows]
    return {
        "safety_episodes_limited": sum(1 for c, s in zip(clipped, stepped, strict=True) if c or s),
        "safety_clipped_steps": sum(clipped),
        "safety_step_limited_steps": sum(stepped),
        "safety_qpos_outside_steps": sum(int(r.get("safety_qpos_outside_steps", 0)) for r in rows),
        "safety_largest_change": max(float(r["safety_largest_change"]) for r in rows),
    }


def summarize(records: list[dict[str, Any]], task: str, policy: str, seeds: list[int]) -> dict[str, Any]:
    """Aggregate the records of `seeds` (all must be present)."""
    by_seed = {r["seed"]: r for r in records}
    missing = [s for s in seeds if s not in by_seed]
    if missing:
        raise InvalidInputError(
            f"no episode records for seeds {missing[:5]}{'...' if len(missing) > 5 else ''}"
        )
    rows = [by_seed[s] for s in seeds]
    success = [bool(r["success"]) for r in rows]
    tci = [float(r["tci"]) for r in rows]
    dist = [float(r["bme_distance"]) for r in rows if r["bme_distance"] is not None]
    if dist and len(dist) != len(rows):
        raise InvalidInputError("bme_distance is null for some episodes and not for others")
    with_task = [r for r in rows if "capacity_margin" in r]  # records written before lack them
    pushed = [r for r in with_task if r["capacity_margin"] is not None]
    margin = [float(r["capacity_margin"]) for r in pushed]
    margin_min = [float(r["capacity_margin_min"]) for r in pushed]
    shape = [float(r["tci_normalized"]) for r in pushed]
    return {
        "task": task,
        "policy": policy,
        "episodes": len(rows),
        "msr": float(np.mean(success)),
        "successes": int(sum(success)),
        "tci_mean": float(np.mean(tci)),
        "tci_std": _std(tci),
        "bme_distance_mean": float(np.mean(dist)) if dist else None,
        "bme_distance_std": _std(dist),
        "mra": float(np.mean(np.exp(-np.asarray(dist)))) if dist else None,
        "capacity_margin_mean": _mean(margin),
        "capacity_margin_std": _std(margin),
        "capacity_margin_min_mean": _mean(margin_min),
        "capacity_margin_min_std": _std(margin_min),
        "tci_normalized_mean": _mean(shape),
        "tci_normalized_std": _std(shape),
        "task_metric_episodes": len(with_task),
        "pushing_episodes": len(pushed),
        "push_steps_mean": _mean([float(r["push_steps"]) for r in with_task]),
        **_safety_summary(rows),
        "difficulty_mean": float(np.mean([r["difficulty"] for r in rows])),
        "fps": FPS,
        "seeds": list(seeds),
        "metrics": {
            "msr": "fraction of episodes whose task success test holds at the last step",
            "tci": "task compatibility index of the BME, averaged over the steps of an episode",
            "bme_distance": "squared affine-invariant distance d^2(B_t, profile GMR mean at t), averaged "
            "over the steps of an episode (null without a profile)",
            "mra": "mean over episodes of exp(-bme_distance): MRA of the rollouts against the policy's "
            "profile",
            "capacity_margin": "min over the task directions of guaranteed capacity / demand (uncapped), "
            "averaged over the steps where some arm joint works at >= push_effort of its limit, then "
            "over the episodes that pushed (pushing_episodes of task_metric_episodes)",
            "capacity_margin_min": "the same, the minimum over an episode's push steps",
            "tci_normalized": "the paper's normalised (shape-only) TCI of the BME along the task "
            "directions, averaged over the push steps, then over the episodes that pushed",
            "std": "population standard deviation over episodes (ddof 0)",
        },
    }


def plot_summary(
    records: list[dict[str, Any]], path: str | Path, title: str = "", difficulty_name: str = "difficulty"
) -> Path:
    """Per-episode TCI (and bme_distance, capacity_margin when every episode has one) against the
    hidden difficulty, coloured by success."""
    from manidp.viz.style import plt, save_figure

    diff = np.array([r["difficulty"] for r in records], dtype=float)
    ok = np.array([bool(r["success"]) for r in records])
    panels = [("tci", "mean TCI")]
    if records and all(r["bme_distance"] is not None for r in records):
        panels.append(("bme_distance", "mean d²(BME, profile)"))
    if records and all(r.get("capacity_margin") is not None for r in records):
        panels.append(("capacity_margin", "capacity margin (push steps)"))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), squeeze=False)
    for ax, (key, label) in zip(axes[0], panels, strict=True):
        y = np.array([r[key] for r in records], dtype=float)
        for mask, color, name in ((ok, "tab:green", "success"), (~ok, "tab:red", "failure")):
            ax.scatter(diff[mask], y[mask], c=color, label=f"{name} ({int(mask.sum())})", s=24)
        ax.set_xlabel(f"hidden difficulty: {difficulty_name}")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    return save_figure(fig, path)


# ------------------------------------------------------------------ the evaluation
def evaluate_policy(make_policy: Callable[[], Any], cfg: EvalConfig, progress: bool = True) -> dict[str, Any]:
    """Run `cfg.episodes` seeded episodes of the policy made by `make_policy` on `cfg.task`, write
    the outputs described in the module docstring to `cfg.out`, and return the summary."""
    cfg.check()
    out = cfg.out
    policy = _check_policy(make_policy())
    name = cfg.label or policy_name(policy)
    prepare_output_dir(out)
    records = load_records(out)
    _check_folder(out, cfg.identity(name), bool(records))
    done = {r["seed"]: r for r in records}
    todo = [s for s in cfg.seeds if s not in done]
    video_seeds = set(cfg.seeds[: cfg.video])
    if cfg.workers > 1 and len(todo) > 1:
        try:
            pickle.dumps(make_policy)
        except Exception as err:
            raise InvalidInputError(
                "with workers > 1, make_policy must be picklable (a module-level function or a "
                f"functools.partial of one), got {make_policy!r} ({err})"
            ) from err

    current = [done[s] for s in cfg.seeds if s in done]
    bar = tqdm(
        total=len(cfg.seeds),
        initial=len(current),
        disable=not progress,
        desc=f"eval {name} on {cfg.task}",
        unit="ep",
    )

    def show() -> None:
        if current:
            bar.set_postfix(msr=f"{np.mean([r['success'] for r in current]):.2f}")

    show()
    with (out / EPISODES_FILE).open("a", encoding="utf-8") as jsonl:

        def finish(rec: dict[str, Any]) -> None:
            jsonl.write(json.dumps(rec, allow_nan=False) + "\n")
            jsonl.flush()
            os.fsync(jsonl.fileno())
            done[rec["seed"]] = rec
            current.append(rec)
            bar.update(1)
            show()

        try:
            if cfg.workers == 1 or len(todo) <= 1:
                runner = EpisodeRunner(policy, cfg)
                try:
                    for seed in todo:
                        finish(runner.run(seed, seed in video_seeds))
                finally:
                    runner.close()
            else:
                del policy  # each worker builds its own
                ctx = multiprocessing.get_context("spawn")
                with ProcessPoolExecutor(
                    min(cfg.workers, len(todo)),
                    mp_context=ctx,
                    initializer=_init_worker,
                    initargs=(make_policy, cfg),
                ) as pool:
                    pending = {pool.submit(_run_in_worker, s, s in video_seeds) for s in todo}
                    try:
                        while pending:
                            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                            for fut in finished:
                                finish(fut.result())
                    except BrokenProcessPool as err:
                        raise ManidpError(
                            "an evaluation worker process died (make_policy() or building the environment "
                            "failed there, or it ran out of memory); its error is printed above. A task "
                            "registered only in this process must be registered by make_policy() too; "
                            "workers=1 runs in this process"
                        ) from err
                    except BaseException:
                        pool.shutdown(wait=False, cancel_futures=True)
                        raise
        finally:
            bar.close()

    summary = summarize(list(done.values()), cfg.task, name, cfg.seeds)
    write_json_atomic(out / SUMMARY_FILE, summary)
    if cfg.plot:
        plot_summary(
            [done[s] for s in cfg.seeds],
            out / "summary.png",
            title=f"{name} on {cfg.task}: MSR {summary['msr']:.2f} over {summary['episodes']} episodes",
            difficulty_name=TASKS[cfg.task].info.difficulty_name,
        )
    return summary
