"""Feature statistics in the form LeRobot v3.0 keeps them (written here from its documented layout,
not from its code).

Every feature, numeric or camera, gets `min`, `max`, `mean`, `std`, `count` and the quantiles
`q01`, `q10`, `q50`, `q90`, `q99`:

- numeric (T, n) columns: per value over the episode's rows, each a list of n numbers; `count` is
  [T]. Quantiles are exact here (linear interpolation; LeRobot estimates them from histograms, so the
  two agree to the histogram's resolution). With fewer than two rows the quantiles equal the mean.
- cameras: per colour channel over a sample of the episode's frames (evenly spaced, about T^0.75 of
  them, at least 100 or all, at most 10000), each frame strided down to about 150 pixels along its
  longer side when that side is 300 pixels or more; values scaled to [0, 1] and shaped (3, 1, 1);
  `count` is [number of frames sampled].

A dataset's statistics (`meta/stats.json`) merge the episodes' as LeRobot does when it appends or
edits episodes: min of mins, max of maxes, count-weighted mean, pooled std (within plus between
episodes) and count-weighted means of the episodes' quantiles.
"""

from __future__ import annotations

from typing import Any

import numpy as np

QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
STAT_NAMES = ("min", "max", "mean", "std", "count", *QUANTILES)


def numeric_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Statistics of one episode's numeric column: (T,) or (T, n) values -> arrays of shape (n,)
    ((1,) for a scalar column); min and max keep the column's dtype (integers stay integers)."""
    v = np.asarray(values)
    v = v.reshape(len(v), -1)
    if len(v) == 0:
        raise ValueError("statistics need at least one row")
    wide = v.astype(np.float64)
    mean = wide.mean(0)
    stats = {
        "min": v.min(0),
        "max": v.max(0),
        "mean": mean,
        "std": wide.std(0),
        "count": np.array([len(v)], dtype=np.int64),
    }
    for key, q in QUANTILES.items():
        stats[key] = mean.copy() if len(v) < 2 else np.quantile(wide, q, axis=0)
    return stats


def sample_frame_indices(steps: int) -> np.ndarray:
    """Which of an episode's `steps` frames the camera statistics look at: evenly spaced,
    int(steps ** 0.75) of them but at least min(100, steps) and at most 10000."""
    n = max(min(100, steps), min(int(steps**0.75), 10_000))
    return np.round(np.linspace(0, steps - 1, n)).astype(int)


def image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel statistics in [0, 1], each (3, 1, 1), of an episode's (T, H, W, 3) uint8 frames,
    taken on the sampled, strided frames described in the module docstring."""
    frames = np.asarray(frames)
    picked = frames[sample_frame_indices(len(frames))]
    h, w = picked.shape[1:3]
    if max(h, w) >= 300:
        stride = max(1, int(max(h, w) / 150))
        picked = picked[:, ::stride, ::stride]
    pixels = picked.reshape(-1, picked.shape[-1])
    stats = _uint8_stats(pixels) if pixels.dtype == np.uint8 else numeric_stats(pixels.astype(np.float64))
    stats = {k: np.asarray(v, dtype=np.float64).reshape(-1, 1, 1) / 255.0 for k, v in stats.items()}
    stats["count"] = np.array([len(picked)], dtype=np.int64)
    return stats


def _uint8_stats(pixels: np.ndarray) -> dict[str, np.ndarray]:
    """`numeric_stats` of (N, C) uint8 values from their 256-bin counts: the same numbers (quantiles
    by linear interpolation between order statistics), without sorting millions of pixels."""
    values = np.arange(256, dtype=np.float64)
    out: dict[str, list[float]] = {k: [] for k in ("min", "max", "mean", "std", *QUANTILES)}
    for c in range(pixels.shape[1]):
        counts = np.bincount(pixels[:, c], minlength=256).astype(np.float64)
        n = counts.sum()
        cum = np.cumsum(counts)
        order = lambda k, cum=cum: values[np.searchsorted(cum, k, side="right")]  # noqa: E731  k-th smallest
        mean = float((values * counts).sum() / n)
        out["min"].append(order(0))
        out["max"].append(order(n - 1))
        out["mean"].append(mean)
        out["std"].append(float(np.sqrt((counts * (values - mean) ** 2).sum() / n)))
        for key, q in QUANTILES.items():
            if n < 2:
                out[key].append(mean)
                continue
            h = (n - 1) * q
            lo = np.floor(h)
            a, b = order(lo), order(min(lo + 1, n - 1))
            out[key].append(float(a + (h - lo) * (b - a)))
    return {k: np.array(v) for k, v in out.items()}


def merge_stats(episodes: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """One feature's statistics over several episodes (see the module docstring)."""
    counts = np.array([int(s["count"][0]) for s in episodes], dtype=np.float64)
    total = counts.sum()
    shape = (-1,) + (1,) * (np.asarray(episodes[0]["mean"]).ndim)
    w = (counts / total).reshape(shape)
    means = np.stack([np.asarray(s["mean"], dtype=np.float64) for s in episodes])
    var = np.stack([np.asarray(s["std"], dtype=np.float64) ** 2 for s in episodes])
    mean = (w * means).sum(0)
    out = {
        "min": np.min(np.stack([s["min"] for s in episodes]), axis=0),
        "max": np.max(np.stack([s["max"] for s in episodes]), axis=0),
        "mean": mean,
        "std": np.sqrt((w * (var + (means - mean) ** 2)).sum(0)),
        "count": np.array([int(total)], dtype=np.int64),
    }
    for key in QUANTILES:
        out[key] = (w * np.stack([np.asarray(s[key], dtype=np.float64) for s in episodes])).sum(0)
    return out


def as_lists(stats: dict[str, np.ndarray]) -> dict[str, Any]:
    """Statistics as plain (nested) lists, the form both stats.json and the episodes' parquet
    columns hold."""
    return {k: np.asarray(stats[k]).tolist() for k in STAT_NAMES}
