"""Plots of manipulability profiles: demonstrations against reproduced profiles.

Inputs are numpy arrays or tensors: demonstrations t (D, T) seconds and X (D, T, d, d) SPD;
predictions a mapping name -> (M, d, d) matrices at the query times (M,). A predicted matrix that
is not SPD (the flat baseline can leave the cone) is shown as such, never silently fixed.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from manidp.viz.style import DEMO_COLOR, line_style, method_color, plt, save_figure

AXIS_NAMES = "xyz"


def _np(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x, dtype=np.float64)


def plot_eigenvalue_profiles(
    t_demo: Any, x_demo: Any, t_query: Any, predictions: Mapping[str, Any], path: str | Path, title: str = ""
) -> Path:
    """One panel per eigenvalue (largest first), log scale, demos in grey; steps where a
    prediction has a non-positive eigenvalue (outside the SPD cone) are shaded in its colour."""
    t_demo, x_demo, t_query = _np(t_demo), _np(x_demo), _np(t_query)
    d = x_demo.shape[-1]
    ev_demo = np.linalg.eigvalsh(x_demo)[..., ::-1]
    fig, axes = plt.subplots(1, d, figsize=(4.2 * d, 3.4), sharex=True, layout="constrained")
    axes = np.atleast_1d(axes)
    for i, ax in enumerate(axes):
        for j in range(t_demo.shape[0]):
            ax.plot(
                t_demo[j],
                ev_demo[j, :, i],
                color=DEMO_COLOR,
                lw=0.8,
                label="demonstrations" if j == 0 else None,
            )
        for k, (name, pred) in enumerate(predictions.items()):
            ev = np.linalg.eigvalsh(0.5 * (_np(pred) + np.swapaxes(_np(pred), -1, -2)))[..., ::-1]
            color = method_color(name, k)
            positive = np.where(ev[:, i] > 0, ev[:, i], np.nan)
            ax.plot(t_query, positive, color=color, lw=1.8, label=name)
            bad = ev[:, -1] <= 0
            if bad.any():
                ax.fill_between(
                    t_query,
                    0,
                    1,
                    where=bad,
                    color=color,
                    alpha=0.15,
                    transform=ax.get_xaxis_transform(),
                    label=f"{name} outside SPD cone" if i == 0 else None,
                )
        ax.set_yscale("log")
        ax.set_xlabel("time [s]")
        ax.set_title(f"eigenvalue {i + 1}")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("ellipsoid eigenvalue")
    axes[0].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def _ellipse(center: np.ndarray, cov: np.ndarray, scale: float, n: int = 64) -> np.ndarray | None:
    """Outline (n, 2) of {c + scale * L u : |u| = 1} with cov = L L^T, None if cov is not SPD."""
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    if w.min() <= 0:
        return None
    ang = np.linspace(0, 2 * np.pi, n)
    circle = np.stack([np.cos(ang), np.sin(ang)], -1)
    return center + scale * (circle * np.sqrt(w)) @ v.T


def plot_ellipsoid_projections(
    t_demo: Any,
    x_demo: Any,
    t_query: Any,
    predictions: Mapping[str, Any],
    path: str | Path,
    n_slices: int = 9,
    title: str = "",
) -> Path:
    """Ellipses of the 2x2 blocks (xy, xz, yz projections of the ellipsoid) at `n_slices` times
    along the trajectory: demonstrations in grey, each method as an outline ('x' where the
    projection is not positive definite)."""
    t_demo, x_demo, t_query = _np(t_demo), _np(x_demo), _np(t_query)
    d = x_demo.shape[-1]
    pairs = [(a, b) for a in range(d) for b in range(a + 1, d)]
    idx = np.linspace(0, len(t_query) - 1, n_slices).round().astype(int)
    spacing = (t_query[-1] - t_query[0]) / max(n_slices - 1, 1)
    radius = np.sqrt(np.linalg.eigvalsh(x_demo).max())
    scale = 0.45 * spacing / radius
    fig, axes = plt.subplots(len(pairs), 1, figsize=(1.3 * n_slices + 2, 2.1 * len(pairs)), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, (a, b) in zip(axes, pairs, strict=True):
        sel = np.ix_([a, b], [a, b])
        for tq in t_query[idx]:
            center = np.array([tq, 0.0])
            for j in range(t_demo.shape[0]):
                step = np.abs(t_demo[j] - tq).argmin()
                pts = _ellipse(center, x_demo[j, step][sel], scale)
                if pts is not None:
                    ax.plot(pts[:, 0], pts[:, 1], color=DEMO_COLOR, lw=0.6)
        for k, (name, pred) in enumerate(predictions.items()):
            pred = _np(pred)
            for n, i in enumerate(idx):
                center = np.array([t_query[i], 0.0])
                pts = _ellipse(center, pred[i][sel], scale)
                label = name if n == 0 else None
                if pts is None:
                    ax.plot(*center, marker="x", color=method_color(name, k), ms=9, mew=2, label=label)
                else:
                    ax.plot(
                        pts[:, 0],
                        pts[:, 1],
                        color=method_color(name, k),
                        lw=1.6,
                        ls=line_style(k),
                        label=label,
                    )
        ax.set_aspect("equal")
        ax.set_yticks([])
        ax.set_ylabel(f"{AXIS_NAMES[a]}{AXIS_NAMES[b]}")
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(fontsize=8, loc="upper right", ncol=3)
    fig.suptitle(title or "ellipsoid projections along the trajectory (grey: demonstrations)")
    return save_figure(fig, path)


def plot_spd_cone(
    x_demo: Any,
    predictions: Mapping[str, Any],
    path: str | Path,
    block: tuple[int, int] = (0, 1),
    title: str = "",
) -> Path:
    """The chosen 2x2 block [[a, c], [c, b]] of every matrix as a point (a, b, c) beside the
    boundary of the SPD cone (a b = c^2): demonstrations in grey, methods as curves."""
    x_demo = _np(x_demo)
    i, j = block
    fig = plt.figure(figsize=(5.5, 5))
    ax = fig.add_subplot(projection="3d")
    r_max = 0.6 * float((x_demo[..., i, i] + x_demo[..., j, j]).max())
    r, th = np.meshgrid(np.linspace(0, r_max, 20), np.linspace(0, 2 * np.pi, 48))
    # boundary a b = c^2 parametrised by a + b = 2 r, (a - b) / 2 = r cos th, c = r sin th
    ax.plot_surface(r + r * np.cos(th), r - r * np.cos(th), r * np.sin(th), color="0.85", alpha=0.25, lw=0)
    for demo in x_demo:
        ax.plot(demo[:, i, i], demo[:, j, j], demo[:, i, j], color=DEMO_COLOR, lw=0.7)
    for k, (name, pred) in enumerate(predictions.items()):
        pred = _np(pred)
        ax.plot(
            pred[:, i, i],
            pred[:, j, j],
            pred[:, i, j],
            color=method_color(name, k),
            lw=2,
            ls=line_style(k),
            label=name,
        )
    ax.set_xlim(0, 2 * r_max)
    ax.set_ylim(0, 2 * r_max)
    ax.set_zlim(-r_max, r_max)
    ax.set_xlabel(f"M{AXIS_NAMES[i]}{AXIS_NAMES[i]}")
    ax.set_ylabel(f"M{AXIS_NAMES[j]}{AXIS_NAMES[j]}")
    ax.set_zlabel(f"M{AXIS_NAMES[i]}{AXIS_NAMES[j]}")
    ax.legend(fontsize=8)
    ax.set_title(title or "profiles in the SPD cone (2x2 block)")
    return save_figure(fig, path)
