"""Fig. 5 of the paper: the entries of the BMEs over time, demonstrations against learned profiles.

Inputs are arrays: demonstrations as lists (they may differ in length) of times (T_j,) [s] and BMEs
(T_j, 3, 3); profiles a mapping name -> (M, 3, 3) at the query times (M,); the GMM centres as
times (K,) and matrices (K, 3, 3). Units are those of the ellipsoids (e.g. m^2/s^2 for velocity
BMEs with unit joint speeds).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from manidp.errors import ShapeError
from manidp.viz.profiles import AXIS_NAMES, _np
from manidp.viz.style import DEMO_COLOR, line_style, method_color, plt, save_figure

ENTRIES = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
"""The six independent entries of a 3x3 symmetric matrix: the diagonal first, as Mandel order."""


def plot_bme_profile(
    t_demos: Sequence[Any],
    x_demos: Sequence[Any],
    t_query: Any,
    profiles: Mapping[str, Any],
    path: str | Path,
    centres: tuple[Any, Any] | None = None,
    title: str = "",
) -> Path:
    """One panel per entry B_ij (2 x 3 grid): each demonstration in grey, each profile as a line
    (dashed after the first), the GMM centres (mu_t,k, M_k[i, j]) as black dots."""
    if len(t_demos) != len(x_demos) or not t_demos:
        raise ShapeError(
            f"need as many demonstration times as BMEs (>= 1), got {len(t_demos)}, {len(x_demos)}"
        )
    t_query = _np(t_query)
    fig, axes = plt.subplots(2, 3, figsize=(11, 5.2), sharex=True, layout="constrained")
    for ax, (i, j) in zip(axes.ravel(), ENTRIES, strict=True):
        for n, (t, x) in enumerate(zip(t_demos, x_demos, strict=True)):
            x = _np(x)
            if x.ndim != 3 or x.shape[-2:] != (3, 3) or len(_np(t)) != len(x):
                raise ShapeError(f"demonstration {n}: expected times (T,) and BMEs (T, 3, 3), got {x.shape}")
            ax.plot(_np(t), x[:, i, j], color=DEMO_COLOR, lw=0.8, label="demonstrations" if n == 0 else None)
        for k, (name, pred) in enumerate(profiles.items()):
            pred = _np(pred)
            ax.plot(
                t_query,
                pred[:, i, j],
                color=method_color(name, k),
                lw=1.8,
                ls=line_style(k),
                label=name,
            )
        if centres is not None:
            ct, cx = _np(centres[0]), _np(centres[1])
            ax.plot(ct, cx[:, i, j], "o", color="black", ms=6, mfc="white", mew=1.5, label="GMM centres")
        ax.set_title(f"B{AXIS_NAMES[i]}{AXIS_NAMES[j]}")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle(title or "BME entries over time")
    return save_figure(fig, path, dpi=100)
