"""The guidance-scale sweep: MSR (with 95% intervals) and TCI against the scale lambda."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from manidp.errors import ShapeError
from manidp.viz.style import plt, save_figure


def plot_scale_sweep(
    scales: Sequence[float],
    msr: Sequence[float],
    ci95: Sequence[Sequence[float]],
    path: str | Path,
    tci: Sequence[float] | None = None,
    chosen: float | None = None,
    trials: int | None = None,
    title: str = "",
) -> Path:
    """MSR per scale with its interval as error bars (left axis), TCI per scale (right axis) when
    given, and the chosen scale as a vertical line. The x axis is symmetric-log (lambda = 0 shown)."""
    s, rate, ci = np.asarray(scales, float), np.asarray(msr, float), np.asarray(ci95, float)
    if s.ndim != 1 or rate.shape != s.shape or ci.shape != (len(s), 2) or not len(s):
        raise ShapeError(f"need scales (n,), msr (n,), ci95 (n, 2); got {s.shape}, {rate.shape}, {ci.shape}")
    order = np.argsort(s)
    s, rate, ci = s[order], rate[order], ci[order]
    fig, ax = plt.subplots(figsize=(6.0, 3.8), layout="constrained")
    label = f"MSR, 95% Wilson interval ({trials} validation episodes)" if trials else "MSR, 95% interval"
    ax.errorbar(
        s, rate, yerr=[rate - ci[:, 0], ci[:, 1] - rate], fmt="o-", color="tab:blue", capsize=3, label=label
    )
    ax.set_xscale("symlog", linthresh=0.1)
    ax.set_xticks(s, [f"{v:g}" for v in s])
    ax.minorticks_off()
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("guidance scale λ")
    ax.set_ylabel("success rate", color="tab:blue")
    ax.grid(alpha=0.3)
    handles = ax.get_legend_handles_labels()[0]
    if chosen is not None:
        handles.append(ax.axvline(chosen, color="0.3", ls=":", label=f"chosen λ = {chosen:g}"))
    if tci is not None:
        t = np.asarray(tci, float)
        if t.shape != (len(s),):
            raise ShapeError(f"tci must have one value per scale ({len(s)}), got shape {t.shape}")
        twin = ax.twinx()
        (line,) = twin.plot(s, t[order], "s--", color="tab:orange", label="mean TCI")
        twin.set_ylabel("mean TCI", color="tab:orange")
        twin.set_ylim(-0.03, 1.03)
        handles.append(line)
    ax.legend(handles=handles, fontsize=8, loc="lower right")
    if title:
        ax.set_title(title)
    return save_figure(fig, path)
