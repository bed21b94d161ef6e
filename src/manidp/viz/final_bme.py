"""Fig. 6 of the paper: final against desired BMEs of rollouts, one panel per method.

Per method: `final` (N, 3, 3), the BME at an episode's last step, `desired` (N, 3, 3), the profile's
GMR mean at that step's time, `d2` (N,), the squared affine-invariant distance between the two
(computed by the caller: viz depends on no other layer), and optionally `success` (N,). The
chosen 2x2 block (the paper shows "the most representative dimension") is drawn as ellipses
centred at the origin: the desired ones dashed black, the final ones green (success) or red
(failure); a last panel shows the distribution of d^2(final, desired).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from manidp.errors import ShapeError
from manidp.viz.profiles import AXIS_NAMES, _ellipse, _np
from manidp.viz.style import method_color, plt, save_figure


def plot_final_vs_desired(
    per_method: Mapping[str, Mapping[str, Any]],
    path: str | Path,
    block: tuple[int, int] = (0, 2),
    max_episodes: int = 50,
    title: str = "",
) -> Path:
    """Ellipse panels of the 2x2 `block` (default xz: reach and vertical) and a box plot of d^2."""
    names = list(per_method)
    if not names:
        raise ShapeError("plot_final_vs_desired needs at least one method")
    fig, axes = plt.subplots(1, len(names) + 1, figsize=(3.6 * (len(names) + 1), 3.6), layout="constrained")
    sel = np.ix_(block, block)
    dists = []
    radius = max(float(np.sqrt(np.linalg.eigvalsh(_np(m["desired"])).max())) for m in per_method.values())
    for ax, name in zip(axes[:-1], names, strict=True):
        m = per_method[name]
        final, desired = _np(m["final"]), _np(m["desired"])
        if final.ndim != 3 or final.shape != desired.shape or final.shape[-2:] != (3, 3):
            raise ShapeError(
                f"{name}: final and desired BMEs must be (N, 3, 3), got {final.shape}, {desired.shape}"
            )
        d2 = _np(m["d2"])
        if d2.shape != (len(final),):
            raise ShapeError(f"{name}: d2 must be ({len(final)},), got {d2.shape}")
        dists.append(d2)
        ok = np.asarray(m.get("success", np.ones(len(final), bool)), dtype=bool)
        for n in range(min(len(final), max_episodes)):
            pts = _ellipse(np.zeros(2), final[n][sel], 1.0)
            if pts is not None:
                ax.plot(pts[:, 0], pts[:, 1], color="tab:green" if ok[n] else "tab:red", lw=0.7, alpha=0.5)
            pts = _ellipse(np.zeros(2), desired[n][sel], 1.0)
            if pts is not None:
                ax.plot(pts[:, 0], pts[:, 1], color="black", lw=1.0, ls="--", alpha=0.6)
        ax.set_title(f"{name}: {int(ok.sum())}/{len(ok)} succeeded", fontsize=9)
        ax.set_xlim(-1.3 * radius, 1.3 * radius)
        ax.set_ylim(-1.3 * radius, 1.3 * radius)
        ax.set_aspect("equal")
        ax.set_xlabel(AXIS_NAMES[block[0]])
        ax.set_ylabel(AXIS_NAMES[block[1]])
        ax.grid(alpha=0.3)
    axes[0].plot([], [], color="black", ls="--", label="desired (profile)")
    axes[0].plot([], [], color="tab:green", label="final, success")
    axes[0].plot([], [], color="tab:red", label="final, failure")
    axes[0].legend(fontsize=7, loc="upper right")
    box = axes[-1]
    parts = box.boxplot(dists, tick_labels=names, patch_artist=True)
    for k, (patch, name) in enumerate(zip(parts["boxes"], names, strict=True)):
        patch.set_facecolor(method_color(name, k))
        patch.set_alpha(0.5)
    box.set_ylabel("d²(final BME, desired BME)")
    box.grid(alpha=0.3)
    fig.suptitle(title or f"final vs desired BMEs ({AXIS_NAMES[block[0]]}{AXIS_NAMES[block[1]]} block)")
    return save_figure(fig, path)
