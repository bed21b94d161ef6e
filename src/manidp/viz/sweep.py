"""The posture sweep of a task's validation: expert success and mean capacity TCI against posture s."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from manidp.errors import InvalidInputError
from manidp.viz.style import plt, save_figure

COMPATIBLE, INCOMPATIBLE = (0.0, 0.25), (0.75, 1.0)  # the experts' posture ranges (manidp.sim.experts)


def plot_posture_sweep(sweep: Mapping[str, Any], path: str | Path, title: str = "") -> Path:
    """Success rate (left axis, [0, 1]) and mean capacity TCI (right axis, [0, 1]) per posture bin,
    from a report's `posture_sweep` ({"postures", "success", "tci", "seeds"}); the compatible and
    incompatible posture ranges are shaded."""
    s = np.asarray(sweep["postures"], dtype=np.float64)
    success = np.asarray(sweep["success"], dtype=np.float64)
    tci = np.asarray(sweep["tci"], dtype=np.float64)
    if not (s.ndim == 1 and s.shape == success.shape == tci.shape and len(s) > 0):
        raise InvalidInputError(
            f"posture_sweep needs postures, success and tci of one equal length, got shapes "
            f"{s.shape}, {success.shape}, {tci.shape}"
        )
    fig, ax = plt.subplots(figsize=(6.4, 3.8), layout="constrained")
    ax.axvspan(*COMPATIBLE, color="tab:green", alpha=0.12, label="compatible range")
    ax.axvspan(*INCOMPATIBLE, color="tab:red", alpha=0.12, label="incompatible range")
    ax.plot(
        s, success, "o-", color="tab:blue", lw=1.8, label=f"success ({sweep.get('seeds', '?')} seeds/bin)"
    )
    ax.set_xlabel("posture s")
    ax.set_ylabel("expert success rate", color="tab:blue")
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlim(s.min() - 0.03, s.max() + 0.03)
    ax.grid(alpha=0.3)
    twin = ax.twinx()
    twin.plot(s, tci, "s--", color="tab:orange", lw=1.5, label="mean capacity TCI")
    twin.set_ylabel("mean capacity TCI", color="tab:orange")
    twin.set_ylim(-0.03, 1.03)
    handles = ax.get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
    ax.legend(handles=handles, loc="lower left", fontsize=8)
    if title:
        ax.set_title(title)
    return save_figure(fig, path)


def plot_guidance_sweep(rows: Mapping[str, Mapping[str, Any]], path: str | Path, title: str = "") -> Path:
    """ManiDP's validation success rate (with its 95 % interval) and mean TCI against the guidance
    scale lambda, one line per task. `rows`: {task: {"scales", "msr", "ci95" [(lo, hi)], "tci"}}."""
    if not rows:
        raise InvalidInputError("the guidance sweep has no tasks to plot")
    fig, (ax_msr, ax_tci) = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
    for i, (task, row) in enumerate(rows.items()):
        s = np.asarray(row["scales"], dtype=np.float64)
        msr = np.asarray(row["msr"], dtype=np.float64)
        ci = np.asarray(row["ci95"], dtype=np.float64).reshape(-1, 2)
        tci = np.asarray(row["tci"], dtype=np.float64)
        if not (s.ndim == 1 and s.shape == msr.shape == tci.shape and ci.shape == (len(s), 2)):
            raise InvalidInputError(f"sweep row {task!r}: scales, msr, ci95 and tci must match in length")
        color = f"C{i}"
        ax_msr.plot(s, msr, "o-", color=color, label=task)
        ax_msr.fill_between(s, ci[:, 0], ci[:, 1], color=color, alpha=0.15)
        ax_tci.plot(s, tci, "o-", color=color, label=task)
    ax_msr.set_xlabel("guidance scale λ")
    ax_msr.set_ylabel("validation success rate (95 % Wilson interval)")
    ax_msr.set_ylim(-0.02, 1.02)
    ax_tci.set_xlabel("guidance scale λ")
    ax_tci.set_ylabel("mean TCI")
    for ax in (ax_msr, ax_tci):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def plot_validity_grid(grid: Mapping[str, Any], path: str | Path, title: str = "") -> Path:
    """The expert's success rate over posture s (rows) x hidden demand (columns, easy .. hard), from
    a validation report's `grid` ({"postures", "difficulty", "difficulty_name", "success", "seeds"}),
    as a heat map with the rate written in each cell."""
    s = np.asarray(grid["postures"], dtype=np.float64)
    d = np.asarray(grid["difficulty"], dtype=np.float64)
    rate = np.asarray(grid["success"], dtype=np.float64)
    if rate.shape != (len(s), len(d)) or rate.size == 0:
        raise InvalidInputError(
            f"the validity grid needs success of shape (postures, demands) = ({len(s)}, {len(d)}), "
            f"got {rate.shape}"
        )
    fig, ax = plt.subplots(figsize=(5.6, 4.0), layout="constrained")
    image = ax.imshow(rate, origin="lower", cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    ax.set_xticks(range(len(d)), [f"{x:.3g}" for x in d])
    ax.set_yticks(range(len(s)), [f"{x:.2g}" for x in s])
    ax.set_xlabel(f"hidden demand: {grid.get('difficulty_name', 'difficulty')}")
    ax.set_ylabel("posture s (0 compatible .. 1 incompatible)")
    for i in range(len(s)):
        for j in range(len(d)):
            ax.text(j, i, f"{rate[i, j]:.2f}", ha="center", va="center", fontsize=8)
    fig.colorbar(image, ax=ax, label=f"expert success ({grid.get('seeds', '?')} seeds per cell)")
    if title:
        ax.set_title(title)
    return save_figure(fig, path)
