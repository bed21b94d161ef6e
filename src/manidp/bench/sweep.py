"""`manidp bench --sweep scale=...`: ManiDP's validation MSR and TCI against the guidance scale.

Makes (or reuses) each task's demonstrations, profile and DP network, evaluates ManiDP at every
scale on the validation seeds (scale 0 is DP from the same weights) and writes
OUT/sweep/sweep.json, sweep.csv and sweep.png. The validation folders are the tuning stage's
(OUT/<task>/tune/scale_<l>/), so a sweep and a bench run reuse each other's episodes.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from manidp.bench.config import BenchConfig
from manidp.bench.executor import LocalExecutor, RayExecutor, make_executor
from manidp.bench.pipeline import PAPER, Plan, prepare_networks, tune
from manidp.errors import InvalidInputError
from manidp.eval.stats import wilson_interval
from manidp.utils.io import prepare_output_dir, write_json_atomic, write_text_atomic

SWEEP_FIELDS = (
    "task",
    "scale",
    "successes",
    "trials",
    "msr",
    "ci95_low",
    "ci95_high",
    "tci_mean",
    "tci_std",
    "bme_distance_mean",
)


def parse_sweep(text: str) -> list[float]:
    """'scale=0,0.1,0.5' -> [0.0, 0.1, 0.5]: distinct finite scales >= 0, in the given order."""
    name, sep, values = text.partition("=")
    expected = f"expected scale=L1,L2,... (distinct finite numbers >= 0), got {text!r}"
    if name.strip() != "scale" or not sep:
        raise InvalidInputError(expected)
    try:
        scales = [float(v) for v in values.split(",")]
    except ValueError:
        raise InvalidInputError(expected) from None
    if (
        not scales
        or any(not (s >= 0 and s < float("inf")) for s in scales)
        or len(set(scales)) != len(scales)
    ):
        raise InvalidInputError(expected)
    return scales


def run_sweep(
    cfg: BenchConfig,
    out: str | Path,
    scales: list[float],
    executor: LocalExecutor | RayExecutor | None = None,
) -> dict[str, Any]:
    """The sweep of `scales` over cfg.tasks on cfg.val_trials validation episodes; its data."""
    cfg.check()
    if not scales:
        raise InvalidInputError("the sweep needs at least one scale")
    out = prepare_output_dir(out)
    plan = Plan(cfg, out)
    executor = executor or make_executor(cfg.workers, cfg.ray, cfg.threads)
    prepare_networks(plan, executor, ("dp",))
    per_task = tune(plan, executor, cfg.tasks, [(PAPER, s) for s in scales])
    rows: dict[str, dict[str, Any]] = {}
    for task, records in per_task.items():
        res = [records[(PAPER, s)]["result"] for s in scales]
        cis = [wilson_interval(r["successes"], r["episodes"]) for r in res]
        rows[task] = {
            "kind": cfg.kind(task),
            "scales": list(scales),
            "successes": [r["successes"] for r in res],
            "trials": cfg.val_trials,
            "msr": [r["msr"] for r in res],
            "ci95": [[c.low, c.high] for c in cis],
            "tci": [r["tci_mean"] for r in res],
            "tci_std": [r["tci_std"] for r in res],
            "bme_distance": [r["bme_distance_mean"] for r in res],
        }
    data = {
        "seeds": [cfg.val_seed, cfg.val_seed + cfg.val_trials - 1],
        "variant": cfg.guidance_variant,
        "note": "validation seeds; scale 0 is DP from the same weights",
        "tasks": rows,
    }
    folder = out / "sweep"
    write_json_atomic(folder / "sweep.json", data)
    write_text_atomic(folder / "sweep.csv", sweep_csv(rows))
    from manidp.viz.sweep import plot_guidance_sweep

    plot_guidance_sweep(
        rows, folder / "sweep.png", title=f"ManiDP on {cfg.val_trials} validation episodes per scale"
    )
    return data


def sweep_csv(rows: dict[str, dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=SWEEP_FIELDS, lineterminator="\n")
    writer.writeheader()
    for task, row in rows.items():
        for i, s in enumerate(row["scales"]):
            writer.writerow(
                {
                    "task": task,
                    "scale": s,
                    "successes": row["successes"][i],
                    "trials": row["trials"],
                    "msr": row["msr"][i],
                    "ci95_low": row["ci95"][i][0],
                    "ci95_high": row["ci95"][i][1],
                    "tci_mean": row["tci"][i],
                    "tci_std": row["tci_std"][i],
                    "bme_distance_mean": row["bme_distance"][i],
                }
            )
    return buf.getvalue()


def format_sweep(data: dict[str, Any]) -> str:
    lines = []
    for task, row in data["tasks"].items():
        lines.append(f"{task} ({row['kind']}), {row['trials']} validation episodes per scale:")
        for i, s in enumerate(row["scales"]):
            lo, hi = row["ci95"][i]
            lines.append(
                f"  lambda {s:<5g} {row['successes'][i]:3d}/{row['trials']} [{lo:.2f}, {hi:.2f}]  "
                f"TCI {row['tci'][i]:.3f}"
            )
    return "\n".join(lines)
