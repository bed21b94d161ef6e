"""The summary of an evaluation's records (`summarize`: MSR, TCI, BME distance, MRA, task figures,
safety counts) and its per-episode plot (`plot_summary`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from manidp.errors import InvalidInputError
from manidp.eval.eval_config import FPS


def _std(values: list[float]) -> float | None:
    return float(np.std(values)) if values else None


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _safety_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Where safety limits were applied (evaluations with `EvalConfig.safety`): episodes and steps."""
    limited = [r for r in rows if "safety_clipped_steps" in r]
    if not limited:
        return {}
    if len(limited) != len(rows):
        raise InvalidInputError(
            f"{len(limited)} of {len(rows)} episode records were run with safety limits and the others "
            "without; one folder holds one configuration: evaluate again into another folder"
        )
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
