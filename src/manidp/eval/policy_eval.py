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
  folder or profile of the same name), observation cameras or safety limits (with or without) is
  refused: the stored configuration and this run's are compared whole, both ways.
- `summary.json` (atomic): MSR, TCI and bme_distance mean / std (over episodes, ddof 0),
  MRA = mean over episodes of exp(-bme_distance), capacity_margin and tci_normalized mean / std
  (over the episodes that pushed; their count), the task, the policy, the seeds.
- `videos/episode_<seed>.mp4` for the first `cfg.video` episodes (only when they run).
- `summary.png`: each episode's TCI (and bme_distance) against its hidden difficulty, coloured
  by success.

The BME of step k is the observation before action k (k = 0 .. T-1, the recorded episode), so
its time is k / fps with fps = 10 (the control rate).

This module runs the evaluation; its parts live beside it: `eval_config` (EvalConfig, the
identity of a run, policy fingerprints), `episode_runner` (one episode by seed, worker processes),
`run_folder` (records, the stored configuration and its check) and `summary` (aggregates, plot).
Their public names are importable from here as before.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import pickle
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from manidp.errors import InvalidInputError, ManidpError
from manidp.eval.episode_runner import (
    TASK_KEYS,
    EpisodeRunner,
    check_policy,
    episode_generator,
    init_worker,
    policy_name,
    run_in_worker,
)
from manidp.eval.eval_config import CONFIG_FORMAT, EVAL_SEED, FPS, EvalConfig, policy_source
from manidp.eval.run_folder import (
    CONFIG_FILE,
    EPISODES_FILE,
    RECORD_KEYS,
    SUMMARY_FILE,
    check_folder,
    load_records,
)
from manidp.eval.summary import plot_summary, summarize
from manidp.sim.tasks import TASKS
from manidp.utils.io import prepare_output_dir, write_json_atomic

__all__ = [
    "CONFIG_FILE",
    "CONFIG_FORMAT",
    "EPISODES_FILE",
    "EVAL_SEED",
    "FPS",
    "RECORD_KEYS",
    "SUMMARY_FILE",
    "TASK_KEYS",
    "EpisodeRunner",
    "EvalConfig",
    "episode_generator",
    "evaluate_policy",
    "load_records",
    "plot_summary",
    "policy_name",
    "policy_source",
    "summarize",
]


def evaluate_policy(make_policy: Callable[[], Any], cfg: EvalConfig, progress: bool = True) -> dict[str, Any]:
    """Run `cfg.episodes` seeded episodes of the policy made by `make_policy` on `cfg.task`, write
    the outputs described in the module docstring to `cfg.out`, and return the summary."""
    cfg.check()
    out = cfg.out
    policy = check_policy(make_policy())
    name = cfg.label or policy_name(policy)
    prepare_output_dir(out)
    records = load_records(out)
    check_folder(out, cfg.identity(name), bool(records))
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
                    initializer=init_worker,
                    initargs=(make_policy, cfg),
                ) as pool:
                    pending = {pool.submit(run_in_worker, s, s in video_seeds) for s in todo}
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
