"""Fitting the GMM-GMR policy to demonstrations: their commanded joint targets against time.

Each episode contributes the samples (t_k, a_k), t_k = k / fps (k = 0 .. T-1), a_k its `/action`
row (the joint targets the expert commanded after observation k). K is given or chosen by BIC.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from manidp.data.dataset import Episode, episode_files
from manidp.data.episodes import read_actions_and_attrs
from manidp.errors import FileFormatError, InvalidInputError, ShapeError
from manidp.learning.vector_gmm import select_by_bic
from manidp.policies.gmr.config import GMRConfig
from manidp.policies.gmr.policy import GMRPolicy
from manidp.utils.io import write_json_atomic

SUMMARY_FILE = "fit_summary.json"
EpisodeSource = str | Path | Episode | np.ndarray


@dataclass
class Demonstration:
    """One episode's actions (T, action_dim) and first object position (3,) or None."""

    name: str
    action: np.ndarray
    object_start: np.ndarray | None


def _read_file(path: Path) -> Demonstration:
    action, _ = read_actions_and_attrs(path)
    start = None
    with h5py.File(path, "r") as f:
        key = "/observations/object_state"
        if key in f and f[key].ndim == 2 and f[key].shape[0] > 0 and f[key].shape[1] >= 3:
            start = np.asarray(f[key][0, :3], dtype=np.float64)
    return Demonstration(str(path), action, start)


def _demonstration(item: EpisodeSource, i: int) -> Demonstration:
    if isinstance(item, Episode):
        obj = item.object_state
        start = obj[0, :3].astype(np.float64) if obj.ndim == 2 and obj.shape[1] >= 3 and len(obj) else None
        return Demonstration(str(item.path), np.asarray(item.action, dtype=np.float64), start)
    if isinstance(item, str | Path):
        return _read_file(Path(item))
    if isinstance(item, np.ndarray):
        return Demonstration(f"episode {i} (array)", np.asarray(item, dtype=np.float64), None)
    raise InvalidInputError(
        f"episode {i} is a {type(item).__name__}; expected an HDF5 path, a manidp.data.Episode or an "
        "array of actions (T, action_dim)"
    )


def load_demonstrations(
    data: str | Path | Sequence[EpisodeSource], action_dim: int = 14
) -> list[Demonstration]:
    """The demonstrations of a folder of HDF5 episodes or of a list of paths / Episodes / action
    arrays, each checked: (T >= 2, action_dim) and finite."""
    if isinstance(data, str | Path):
        if not Path(data).is_dir():
            raise FileFormatError(f"{data} is not a folder of HDF5 episodes")
        items: Sequence[EpisodeSource] = episode_files(data)
    else:
        items = list(data)
    if not items:
        raise InvalidInputError("no episodes given")
    demos = [_demonstration(item, i) for i, item in enumerate(items)]
    for demo in demos:
        a = demo.action
        if a.ndim != 2 or a.shape[1] != action_dim:
            raise ShapeError(f"{demo.name}: actions must be (T, {action_dim}), got shape {a.shape}")
        if len(a) < 2:
            raise InvalidInputError(f"{demo.name}: needs at least 2 steps, got {len(a)}")
        bad = ~np.isfinite(a)
        if bad.any():
            step, col = np.argwhere(bad)[0]
            raise InvalidInputError(
                f"{demo.name}: actions hold NaN or inf ({int(bad.sum())} values; first at step {step}, "
                f"entry {col})"
            )
    return demos


def fit_gmr_policy(
    data: str | Path | Sequence[EpisodeSource],
    n_components: int | None = 5,
    *,
    out: str | Path | None = None,
    **changes: Any,
) -> GMRPolicy:
    """Fit the GMM-GMR policy to demonstrations (a folder of HDF5 episodes, or a list of paths,
    `Episode`s or action arrays (T, action_dim)).

    n_components: K (default 5, the paper's), or None to choose K by BIC over `candidates`
    (default 1..10). On the box lifting and plate wiping demonstrations BIC falls monotonically up
    to the largest K tried: 100 x 80 samples of nearly deterministic, strongly autocorrelated
    trajectories reward every extra component, so BIC measures how finely the curve can be
    followed rather than a number of clusters; hence the fixed default. `changes` override the
    other GMRConfig fields (e.g. object_offset="ik", candidates=range(1, 9)).
    With `out`, writes out/policy (save_pretrained) and out/fit_summary.json (K, the BIC table,
    log-likelihood, timings). The returned policy's `fit_info` holds the same record.
    """
    config = GMRConfig(**{**changes, "n_components": n_components})
    start = time.perf_counter()
    demos = load_demonstrations(data, config.action_dim)
    loaded = time.perf_counter()
    t = np.concatenate([np.arange(len(d.action)) / config.fps for d in demos])
    y = np.concatenate([d.action for d in demos])
    starts = [d.object_start for d in demos if d.object_start is not None]
    reference = np.mean(starts, axis=0) if len(starts) == len(demos) else None
    if config.object_offset == "ik" and reference is None:
        raise InvalidInputError(
            "object_offset 'ik' needs every episode's /observations/object_state (its first 3 values: "
            "the object position)"
        )
    kwargs = {"reg": config.reg, "max_iter": config.max_iter, "tol": config.tol}
    if config.n_components is None:
        gmm, table = select_by_bic(t, y, config.candidates, **kwargs)
        selected_by = "bic"
    else:
        gmm, table = select_by_bic(t, y, [config.n_components], **kwargs)
        selected_by = "given"
    fitted = time.perf_counter()
    ll = next(row["log_likelihood"] for row in table if row["n_components"] == gmm.n_components)
    info = {
        "selected_by": selected_by,
        "bic_table": table,
        "log_likelihood": ll,
        "log_likelihood_per_sample": ll / len(t),
        "n_episodes": len(demos),
        "n_samples": len(t),
        "load_seconds": round(loaded - start, 4),
        "fit_seconds": round(fitted - loaded, 4),
        "source": str(data) if isinstance(data, str | Path) else f"{len(demos)} episodes",
    }
    policy = GMRPolicy(config, gmm, (float(t.min()), float(t.max())), reference, info)
    if out is not None:
        out = Path(out)
        policy.save_pretrained(out / "policy")
        summary = {
            "policy": policy.name,
            "n_components": gmm.n_components,
            "object_offset": config.object_offset,
            "converged": gmm.converged_,
            "n_iter": gmm.n_iter_,
            **info,
        }
        write_json_atomic(out / SUMMARY_FILE, summary)
    return policy
