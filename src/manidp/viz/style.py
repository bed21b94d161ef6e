"""Shared matplotlib setup: a non-interactive backend and one colour per method."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from manidp.utils.io import atomic_path

DEMO_COLOR = "0.6"
METHOD_COLORS = {
    "SPD-GMR": "tab:blue",
    "GMM-GMR": "tab:red",
    "ManiDP": "tab:blue",
    "DP": "tab:orange",
    "ACT": "tab:green",
}
FALLBACK_COLORS = ["tab:green", "tab:purple", "tab:orange", "tab:brown"]


def method_color(name: str, index: int) -> str:
    return METHOD_COLORS.get(name, FALLBACK_COLORS[index % len(FALLBACK_COLORS)])


def line_style(index: int) -> str:
    """Solid for the first method, dashed after it, so that coinciding profiles stay visible."""
    return "-" if index == 0 else "--"


def save_figure(fig: plt.Figure, path: str | Path, dpi: int = 120) -> Path:
    """Save atomically (temporary file, then rename) and close the figure."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return Path(path)
