"""Recording scripted demonstrations: successful episodes only, posture drawn per episode.

Episode k of a run tries seeds base_seed, base_seed + 1, ... in order; each seed draws the
expert's posture uniformly in [0, 1] (as teleoperators vary; `posture="mixed"`, the default) or in
the compatible / incompatible range of `manidp.sim.experts.POSTURE_RANGES`, and only successful episodes are
written, as `episode_0000.hdf5`, ... (native HDF5, see `EpisodeRecord.save`). A run is resumable:
existing episodes are kept and the search continues after the last seed they used.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from tqdm.auto import tqdm

from manidp.sim.env import BimanualEnv
from manidp.sim.experts import POSTURE_RANGES, make_expert
from manidp.sim.rollout import EpisodeRecord, run_episode


@dataclass
class DemoConfig:
    task: str
    n: int = 100
    out: Path = Path("runs/demos")
    workers: int = 1
    cameras: tuple[str, ...] = ()
    base_seed: int = 0
    max_tries_per_demo: int = 20
    posture: str = "mixed"  # "mixed" ([0, 1]), "compatible" or "incompatible"


POSTURE_CHOICES = ("mixed", *POSTURE_RANGES)


def posture_for_seed(seed: int, posture: str = "mixed") -> float:
    """The posture parameter drawn for an episode seed: uniform in [0, 1] ("mixed") or in the
    named range, reproducible (the same uniform draw, mapped onto the range)."""
    if posture not in POSTURE_CHOICES:
        raise ValueError(f"posture must be one of {list(POSTURE_CHOICES)}, got {posture!r}")
    lo, hi = (0.0, 1.0) if posture == "mixed" else POSTURE_RANGES[posture]
    return float(lo + (hi - lo) * np.random.default_rng([seed, 7919]).uniform(0.0, 1.0))


def record_demo(
    task: str,
    seed: int,
    cameras: tuple[str, ...] = (),
    env: BimanualEnv | None = None,
    posture: str = "mixed",
) -> EpisodeRecord:
    """One scripted episode of `task` with the seed's posture (successful or not)."""
    own = env is None
    env = env or BimanualEnv(task, cameras=cameras)
    try:
        posture = posture_for_seed(seed, posture)
        record = run_episode(
            env, make_expert(task, posture=posture, seed=seed), seed, record_images=bool(cameras)
        )
        record.attrs["posture"] = posture
        return record
    finally:
        if own:
            env.close()


def _worker(args: tuple[str, list[int], tuple[str, ...], str]) -> list[EpisodeRecord]:
    task, seeds, cameras, posture = args
    env = BimanualEnv(task, cameras=cameras)
    try:
        return [record_demo(task, s, cameras, env, posture) for s in seeds]
    finally:
        env.close()


def existing_episodes(out: Path) -> list[tuple[Path, int]]:
    """(path, seed) of the episodes already in `out`, in file order."""
    found = []
    for path in sorted(out.glob("episode_*.hdf5")):
        with h5py.File(path, "r") as f:
            found.append((path, int(f.attrs["seed"])))
    return found


def generate_demos(cfg: DemoConfig) -> dict:
    """Record until `cfg.n` successful episodes exist in `cfg.out`; returns a summary (also saved
    as `summary.json`)."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    have = existing_episodes(out)
    next_seed = max((s for _, s in have), default=cfg.base_seed - 1) + 1
    count, tried, failed = len(have), 0, 0
    budget = cfg.n * cfg.max_tries_per_demo
    bar = tqdm(total=cfg.n, initial=min(count, cfg.n), desc=f"demos {cfg.task}", unit="demo")
    batch = max(1, cfg.workers) * 2

    def batches() -> Iterator[list[int]]:
        seed = next_seed
        while True:
            yield list(range(seed, seed + batch))
            seed += batch

    pool = ProcessPoolExecutor(cfg.workers) if cfg.workers > 1 else None
    try:
        for seeds in batches():
            if count >= cfg.n or tried >= budget:
                break
            if pool is None:
                records = _worker((cfg.task, seeds, cfg.cameras, cfg.posture))
            else:
                chunks = [seeds[i :: cfg.workers] for i in range(cfg.workers)]
                records = sorted(
                    (r for rs in pool.map(_worker, [(cfg.task, c, cfg.cameras, cfg.posture) for c in chunks]) for r in rs),
                    key=lambda r: r.seed,
                )
            for record in records:
                if count >= cfg.n:
                    break
                tried += 1
                if not record.success:
                    failed += 1
                    continue
                record.save(out / f"episode_{count:04d}.hdf5")
                count += 1
                bar.update(1)
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    summary = {
        "task": cfg.task,
        "episodes": count,
        "requested": cfg.n,
        "tried_this_run": tried,
        "failed_this_run": failed,
        "cameras": list(cfg.cameras),
        "posture": cfg.posture,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
