"""Fig. 4-like picture of BMEs against the SPD cone, read at unit trace.

A 2x2 block [[a, c], [c, b]] is positive definite iff a + b > 0 and ((a - b) / (a + b))^2 +
(2 c / (a + b))^2 < 1: the cone's cross-section at unit trace is the unit disk. Each block is drawn
as the point x = (a - b) / (a + b) (elongation along the first axis), y = 2 c / (a + b) (tilt), so
the disk's edge is the cone's boundary (a degenerate, flat ellipse), the centre a circle, and a
point outside the disk no ellipse at all. Size (the trace) is factored out; inputs are arrays:
demonstrations (D, T, d, d), profiles name -> (M, d, d).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from manidp.viz.profiles import AXIS_NAMES, _np
from manidp.viz.style import DEMO_COLOR, line_style, method_color, plt, save_figure

BLOCKS = ((0, 1), (0, 2), (1, 2))


def section_coordinates(x: Any, block: tuple[int, int]) -> np.ndarray:
    """(..., 2) unit-trace coordinates of the 2x2 `block` of matrices x (..., d, d); NaN where the
    block's trace is not positive."""
    x = _np(x)
    i, j = block
    a, b, c = x[..., i, i], x[..., j, j], 0.5 * (x[..., i, j] + x[..., j, i])
    s = a + b
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.stack([(a - b) / s, 2 * c / s], -1)
    out[s <= 0] = np.nan
    return out


def plot_cone_sections(
    x_demo: Any, profiles: Mapping[str, Any], path: str | Path, zoom: bool = True, title: str = ""
) -> Path:
    """One panel per 2x2 block (xy, xz, yz): demonstrations in grey, profiles coloured, the cone's
    boundary as the unit circle (outside: not SPD). With `zoom` each panel frames the data."""
    demos = _np(x_demo)
    fig, axes = plt.subplots(1, len(BLOCKS), figsize=(12, 4.2), layout="constrained")
    ang = np.linspace(0, 2 * np.pi, 361)
    for ax, block in zip(axes, BLOCKS, strict=True):
        ax.fill(np.cos(ang), np.sin(ang), color="0.93", zorder=0)
        ax.plot(np.cos(ang), np.sin(ang), color="0.4", lw=1, label="cone boundary (unit trace)")
        pts = [section_coordinates(demos, block).reshape(-1, 2)]
        for n, demo in enumerate(demos):
            p = section_coordinates(demo, block)
            ax.plot(p[:, 0], p[:, 1], color=DEMO_COLOR, lw=0.8, label="demonstrations" if n == 0 else None)
        for k, (name, pred) in enumerate(profiles.items()):
            p = section_coordinates(pred, block)
            pts.append(p)
            ax.plot(p[:, 0], p[:, 1], color=method_color(name, k), lw=1.8, ls=line_style(k), label=name)
            ax.plot(p[:1, 0], p[:1, 1], "o", color=method_color(name, k), ms=4)
        ax.set_aspect("equal")
        if zoom:
            allp = np.concatenate(pts)
            allp = allp[np.isfinite(allp).all(1)]
            if len(allp):
                lo, hi = allp.min(0), allp.max(0)
                half = max(float((hi - lo).max()) * 0.75, 0.08)
                mid = 0.5 * (lo + hi)
                ax.set_xlim(mid[0] - half, mid[0] + half)
                ax.set_ylim(mid[1] - half, mid[1] + half)
        else:
            ax.set_xlim(-1.1, 1.1)
            ax.set_ylim(-1.1, 1.1)
        a, b = AXIS_NAMES[block[0]], AXIS_NAMES[block[1]]
        ax.set_xlabel(f"(B{a}{a} - B{b}{b}) / trace")
        ax.set_ylabel(f"2 B{a}{b} / trace")
        ax.set_title(f"{a}{b} block")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(title or "BMEs in the SPD cone, at unit trace (dot: start)")
    return save_figure(fig, path, dpi=100)
