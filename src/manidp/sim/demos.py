"""Recording scripted demonstrations: successful episodes only, posture drawn per episode.

Episode k of a run tries seeds base_seed, base_seed + 1, ... in order; each seed draws the
expert's posture uniformly in [0, 1] (as teleoperators vary; `posture="mixed"`, the default) or in
the compatible / incompatible range of `manidp.sim.experts.POSTURE_RANGES`, and only successful episodes are
written, as `episode_0000.hdf5`, ... (native HDF5, see `EpisodeRecord.save`). A run is resumable:
existing episodes are kept, the next file is numbered after the highest existing index (never the
count, so a gap left by a deleted episode is never refilled over a real one) and the search
continues after the highest seed they used.

Length: by default (`length="done"`) the recording stops when the expert's last phase ends, so
demonstrations differ in length as teleoperated ones do, and success is judged there. With
`length="episode"` it covers the task's whole episode, the expert keeping to its last phase (e.g.
holding the box up) to the end, and success is judged at the last step, as a policy's episode is.
A policy trained on "done" recordings never conditions on a state after the expert's end, yet
must hold box lifting's box up to step 100. Measured on box lifting (100 mixed demonstrations, DP
8000 steps, validation seeds 45000+), the whole-episode recordings did not help at that training
length: 0 of 12 ("done") and 0 of 20 ("episode") succeeded, and both networks failed their own
training seeds too (0 of 10 each): not reproducing its own demonstrations, not the recording's
end, decided there (README, "Why DP fails on v1 box lifting").

`summary.json` records the task, posture, length and cameras (a folder recorded with others is
refused; one recorded before `length` existed holds "done" recordings) and counts the episode
files on disk. Hidden `.episode_*.tmp.hdf5` files left by a killed writer are removed on start.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from tqdm.auto import tqdm

from manidp.errors import FileFormatError, InvalidInputError, ResumeError
from manidp.sim.env import BimanualEnv
from manidp.sim.experts import POSTURE_RANGES, make_expert
from manidp.sim.rollout import EpisodeRecord, run_episode
from manidp.sim.tasks import TASKS
from manidp.utils.io import prepare_output_dir, read_json, write_json_atomic
from manidp.utils.process import die_with_parent

EPISODE_NAME = re.compile(r"^episode_(\d+)\.hdf5$")
SUMMARY_FILE = "summary.json"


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
    length: str = "done"  # "done" (the expert's last phase) or "episode" (the task's whole episode)


POSTURE_CHOICES = ("mixed", *POSTURE_RANGES)
LENGTH_CHOICES = ("done", "episode")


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
    length: str = "done",
) -> EpisodeRecord:
    """One scripted episode of `task` with the seed's posture (successful or not), until the
    expert's last phase ends (`length="done"`) or over the task's whole episode ("episode")."""
    if length not in LENGTH_CHOICES:
        raise InvalidInputError(f"length must be one of {list(LENGTH_CHOICES)}, got {length!r}")
    own = env is None
    env = env or BimanualEnv(task, cameras=cameras)
    try:
        posture = posture_for_seed(seed, posture)
        record = run_episode(
            env,
            make_expert(task, posture=posture, seed=seed),
            seed,
            record_images=bool(cameras),
            until_done=length == "done",
        )
        record.attrs["posture"] = posture
        return record
    finally:
        if own:
            env.close()


def _worker(args: tuple[str, list[int], tuple[str, ...], str, str]) -> list[EpisodeRecord]:
    task, seeds, cameras, posture, length = args
    env = BimanualEnv(task, cameras=cameras)
    try:
        return [record_demo(task, s, cameras, env, posture, length) for s in seeds]
    finally:
        env.close()


def existing_episodes(out: Path) -> list[tuple[Path, int]]:
    """(path, seed) of the episodes already in `out` (files `episode_<index>.hdf5`), by index.
    Hidden temporaries are not episodes; an unreadable episode raises FileFormatError naming it."""
    found = []
    for _, path in _episode_paths(Path(out)):
        try:
            with h5py.File(path, "r") as f:
                seed = int(f.attrs["seed"])
        except KeyError as err:
            raise FileFormatError(
                f"{path} has no 'seed' attribute: it was not recorded by manidp demos"
            ) from err
        except OSError as err:
            raise FileFormatError(
                f"{path} is not a readable HDF5 episode ({err}); delete it to record it again"
            ) from err
        found.append((path, seed))
    return found


def _episode_paths(out: Path) -> list[tuple[int, Path]]:
    return sorted(
        (int(m.group(1)), p) for p in out.glob("episode_*.hdf5") if (m := EPISODE_NAME.match(p.name))
    )


def _check_folder(out: Path, cfg: DemoConfig) -> None:
    """Refuse a folder recorded for another task, posture, length or cameras (by its summary.json
    and the episodes' own task attribute)."""
    want = {"task": cfg.task, "posture": cfg.posture, "length": cfg.length, "cameras": list(cfg.cameras)}
    path = out / SUMMARY_FILE
    if path.exists():
        stored = read_json(path, "demos summary")
        if not isinstance(stored, dict):
            raise FileFormatError(f"{path} is not a demos summary (a JSON object expected)")
        stored.setdefault("length", "done")  # recorded before `length` existed
        diff = [k for k in want if k in stored and stored[k] != want[k]]
        if diff:
            detail = "; ".join(f"{k} {stored[k]!r} there, {want[k]!r} now" for k in diff)
            raise ResumeError(
                f"{out} holds demonstrations recorded with other settings ({detail}); use another --out"
            )
    for _, episode in _episode_paths(out)[:1]:
        task = episode_task(episode)
        if task is not None and task != cfg.task:
            raise ResumeError(
                f"{out} holds episodes of task {task!r} ({episode.name}), not {cfg.task!r}; use another --out"
            )


def episode_task(path: Path) -> str | None:
    """The `task` attribute of a recorded episode file (None if it has none)."""
    try:
        with h5py.File(path, "r") as f:
            task = f.attrs.get("task")
    except OSError as err:
        raise FileFormatError(
            f"{path} is not a readable HDF5 episode ({err}); delete it to record it again"
        ) from err
    return task.decode() if isinstance(task, bytes) else task


def _remove_temporaries(out: Path) -> list[Path]:
    """Delete the hidden `.episode_*.tmp.hdf5` files a killed writer left."""
    stale = sorted(out.glob(".episode_*.tmp.hdf5"))
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


def generate_demos(cfg: DemoConfig) -> dict:
    """Record until `cfg.n` successful episodes exist in `cfg.out`; returns a summary (also saved
    as `summary.json`)."""
    for name in ("n", "workers", "max_tries_per_demo"):
        if int(getattr(cfg, name)) < 1:
            raise InvalidInputError(f"{name} must be at least 1, got {getattr(cfg, name)}")
    if cfg.posture not in POSTURE_CHOICES:
        raise InvalidInputError(f"posture must be one of {list(POSTURE_CHOICES)}, got {cfg.posture!r}")
    if cfg.length not in LENGTH_CHOICES:
        raise InvalidInputError(f"length must be one of {list(LENGTH_CHOICES)}, got {cfg.length!r}")
    if cfg.task not in TASKS:
        raise InvalidInputError(f"unknown task {cfg.task!r}; expected one of {sorted(TASKS)}")
    out = prepare_output_dir(cfg.out)
    _check_folder(out, cfg)
    _remove_temporaries(out)
    have = existing_episodes(out)
    next_seed = max((s for _, s in have), default=cfg.base_seed - 1) + 1
    next_index = max((i for i, _ in _episode_paths(out)), default=-1) + 1
    count, tried, failed = len(have), 0, 0

    def summary() -> dict:
        return {
            "task": cfg.task,
            "episodes": len(_episode_paths(out)),  # counted on disk
            "requested": cfg.n,
            "tried_this_run": tried,
            "failed_this_run": failed,
            "cameras": list(cfg.cameras),
            "posture": cfg.posture,
            "length": cfg.length,
        }

    write_json_atomic(out / SUMMARY_FILE, summary())  # records the folder's settings from the start
    budget = cfg.n * cfg.max_tries_per_demo
    bar = tqdm(total=cfg.n, initial=min(count, cfg.n), desc=f"demos {cfg.task}", unit="demo")
    batch = max(1, cfg.workers) * 2

    def batches() -> Iterator[list[int]]:
        seed = next_seed
        while True:
            yield list(range(seed, seed + batch))
            seed += batch

    pool = ProcessPoolExecutor(cfg.workers, initializer=die_with_parent) if cfg.workers > 1 else None
    try:
        for seeds in batches():
            if count >= cfg.n or tried >= budget:
                break
            if pool is None:
                records = _worker((cfg.task, seeds, cfg.cameras, cfg.posture, cfg.length))
            else:
                chunks = [seeds[i :: cfg.workers] for i in range(cfg.workers)]
                args = [(cfg.task, c, cfg.cameras, cfg.posture, cfg.length) for c in chunks]
                records = sorted((r for rs in pool.map(_worker, args) for r in rs), key=lambda r: r.seed)
            for record in records:
                if count >= cfg.n:
                    break
                tried += 1
                if not record.success:
                    failed += 1
                    continue
                record.save(out / f"episode_{next_index:04d}.hdf5")
                next_index += 1
                count += 1
                bar.update(1)
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    result = summary()
    write_json_atomic(out / SUMMARY_FILE, result)
    return result
