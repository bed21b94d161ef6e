"""Pictures of one episode's manipulability: ellipsoids along the path, eigenvalues, condition."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from manidp.viz.profiles import AXIS_NAMES, _ellipse, _np
from manidp.viz.style import plt, save_figure


def plot_ellipsoids_along_path(
    positions: Any,
    ellipsoids: Any,
    path: str | Path,
    n_ellipses: int = 12,
    title: str = "",
    frame: str = "world",
) -> Path:
    """Three projections (xy, xz, yz) of the path `positions` (T, 3) [m] with the 2x2 blocks of
    `ellipsoids` (T, 3, 3) drawn at `n_ellipses` steps, coloured by time, scaled to fit the path."""
    pos, ell = _np(positions), _np(ellipsoids)
    steps = np.linspace(0, len(pos) - 1, min(n_ellipses, len(pos))).round().astype(int)
    extent = max(float(np.ptp(pos, axis=0).max()), 0.05)
    radius = float(np.sqrt(np.linalg.eigvalsh(ell[steps]).max()))
    scale = 0.12 * extent / radius
    colors = plt.cm.viridis(np.linspace(0, 1, len(steps)))
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6))
    for ax, (a, b) in zip(axes, [(0, 1), (0, 2), (1, 2)], strict=True):
        ax.plot(pos[:, a], pos[:, b], color="0.5", lw=1, zorder=1)
        for color, k in zip(colors, steps, strict=True):
            pts = _ellipse(pos[k, [a, b]], ell[k][np.ix_([a, b], [a, b])], scale)
            if pts is not None:
                ax.plot(pts[:, 0], pts[:, 1], color=color, lw=1.3)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{AXIS_NAMES[a]} [m]")
        ax.set_ylabel(f"{AXIS_NAMES[b]} [m]")
        ax.grid(alpha=0.3)
    sm = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(0, len(pos) - 1))
    fig.colorbar(sm, ax=axes, label="step", shrink=0.8)
    fig.suptitle(title or f"manipulability ellipsoids along the path ({frame} frame, scaled ×{scale:.3g})")
    return save_figure(fig, path)


def plot_eigenvalues_and_condition(
    t: Any, ellipsoids: Any, path: str | Path, tci: Any | None = None, title: str = ""
) -> Path:
    """Eigenvalues (log scale) and condition number over time; TCI too when given."""
    t, ell = _np(t), _np(ellipsoids)
    eig = np.linalg.eigvalsh(ell)[:, ::-1]
    panels = 3 if tci is not None else 2
    fig, axes = plt.subplots(panels, 1, figsize=(8, 2.6 * panels), sharex=True)
    for i in range(eig.shape[1]):
        axes[0].plot(t, eig[:, i], label=f"λ{i + 1}")
    axes[0].set_yscale("log")
    axes[0].set_ylabel("eigenvalue")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, eig[:, 0] / eig[:, -1], color="tab:red")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("condition number")
    if tci is not None:
        axes[2].plot(t, _np(tci), color="tab:green")
        axes[2].set_ylim(0, 1.02)
        axes[2].set_ylabel("TCI")
    axes[-1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)
