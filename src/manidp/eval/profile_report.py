"""The profile-learning benchmark behind `make demo`: SPD-GMR against flat GMM-GMR (Table I).

For each synthetic scenario: generate demonstrations, fit both models on all of them, reproduce
the profile at the demonstrations' time stamps, score it (MRA), and write data and pictures:

    OUT/results.json, OUT/results.csv       MRA per scenario and method
    OUT/report.md                           the table and the pictures, with the settings
    OUT/<scenario>/demos.npz                the demonstrations
    OUT/<scenario>/{spd_gmm,euclidean_gmm}.json   the fitted models
    OUT/<scenario>/{eigenvalues,ellipsoids,spd_cone}.png
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from manidp.data.bme_npz import BMEDemos, save_bme_npz
from manidp.data.synthetic_bme import SyntheticBMEConfig, synthesize_bme_demos
from manidp.eval.profile_metrics import NON_SPD_REL_FLOOR, score_reproduction
from manidp.learning import SPDGMM, EuclideanGMM
from manidp.utils.io import write_json_atomic, write_text_atomic
from manidp.viz.profiles import plot_eigenvalue_profiles, plot_ellipsoid_projections, plot_spd_cone

METHODS = {"SPD-GMR": ("spd_gmm", SPDGMM), "GMM-GMR": ("euclidean_gmm", EuclideanGMM)}


@dataclass
class ProfileBenchmarkConfig:
    out: Path = Path("runs/demo")
    scenarios: tuple[str, ...] = ("turning", "gentle")
    n_demos: int = 5
    n_steps: int = 100
    n_components: int = 5
    seed: int = 0
    plots: bool = True


def fit_and_regress(
    cls: type, n_components: int, t_fit: Any, x_fit: Any, t_queries: Sequence[Any]
) -> tuple[Any, list[torch.Tensor], float]:
    """Fit `cls(n_components)` (SPDGMM or EuclideanGMM) to t_fit (N,) s and x_fit (N, d, d), then
    regress at each time vector of `t_queries` ((T_j,) each). Returns the model, the regressed
    means (T_j, d, d) per query (Euclidean ones may leave the SPD cone) and the seconds taken."""
    start = time.perf_counter()
    model = cls(n_components).fit(t_fit, x_fit)
    flat = np.concatenate([np.asarray(t, dtype=np.float64).reshape(-1) for t in t_queries])
    times, inverse = np.unique(flat, return_inverse=True)  # regress each distinct time once
    means, _ = model.regress(times)
    means = torch.as_tensor(means, dtype=torch.float64)[torch.from_numpy(inverse)]
    sizes = [int(np.asarray(t).size) for t in t_queries]
    return model, list(torch.split(means, sizes)), time.perf_counter() - start


def fit_profiles(demos: BMEDemos, n_components: int) -> dict[str, dict[str, Any]]:
    """Fit every method on the pooled demonstrations and reproduce at their time stamps."""
    t_all, x_all = demos.flat()
    out = {}
    for name, (_, cls) in METHODS.items():
        model, reps, seconds = fit_and_regress(cls, n_components, t_all, x_all, list(demos.t))
        reproduction = torch.stack(reps)
        out[name] = {
            "model": model,
            "reproduction": reproduction,
            "seconds": seconds,
            "score": score_reproduction(demos.X, reproduction),
        }
    return out


def _table_rows(results: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for scenario, per_method in results["scenarios"].items():
        for method, r in per_method["methods"].items():
            rows.append(
                {
                    "scenario": scenario,
                    "method": method,
                    "mra_mean": round(r["mra_mean"], 4),
                    "mra_std": round(r["mra_std"], 4),
                    "non_spd_steps": r["non_spd_steps"],
                    "n_steps": r["n_steps"],
                    "fit_regress_seconds": round(r["fit_regress_seconds"], 3),
                }
            )
    return rows


def _csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def _markdown(results: dict[str, Any], rows: list[dict[str, Any]], cfg: ProfileBenchmarkConfig) -> str:
    lines = [
        "# Manipulability profile learning: SPD-GMR vs flat GMM-GMR",
        "",
        f"{cfg.n_demos} synthetic demonstrations per scenario, {cfg.n_steps} steps at 10 Hz, "
        f"K = {cfg.n_components} components, seed {cfg.seed}.",
        "MRA = exp(-mean_t d^2(demo_t, reproduction_t)), d the affine-invariant distance, "
        "mean ± std over the demonstrations.",
        f"Reproduced matrices outside the SPD cone are projected onto it (eigenvalues clipped at "
        f"{NON_SPD_REL_FLOOR:g} x the largest) before scoring and counted in `non-SPD steps`.",
        "",
        "| scenario | method | MRA | non-SPD steps | MRA on SPD steps | fit + regress [s] |",
        "|---|---|---|---|---|---|",
    ]
    for scenario, per in results["scenarios"].items():
        for method, r in per["methods"].items():
            on_spd = "n/a" if r["mra_on_spd_steps"] is None else f"{r['mra_on_spd_steps']:.4f}"
            lines.append(
                f"| {scenario} | {method} | {r['mra_mean']:.4f} ± {r['mra_std']:.4f} | "
                f"{r['non_spd_steps']} / {r['n_steps']} | {on_spd} | {r['fit_regress_seconds']:.2f} |"
            )
    for scenario in results["scenarios"]:
        lines += ["", f"## {scenario}", ""]
        for pic in ("eigenvalues", "ellipsoids", "spd_cone"):
            if (cfg.out / scenario / f"{pic}.png").exists():
                lines.append(f"![{scenario} {pic}]({scenario}/{pic}.png)")
    return "\n".join(lines) + "\n"


def run_profile_benchmark(cfg: ProfileBenchmarkConfig | None = None) -> dict[str, Any]:
    """Run the benchmark and write its files under `cfg.out`; returns the results dict."""
    cfg = cfg or ProfileBenchmarkConfig()
    out = Path(cfg.out)
    results: dict[str, Any] = {"config": {**asdict(cfg), "out": str(out)}, "scenarios": {}}
    for scenario in tqdm(cfg.scenarios, desc="profile benchmark", unit="scenario"):
        demos = synthesize_bme_demos(
            SyntheticBMEConfig(scenario=scenario, n_demos=cfg.n_demos, n_steps=cfg.n_steps, seed=cfg.seed)
        )
        folder = out / scenario
        save_bme_npz(folder / "demos.npz", demos)
        fitted = fit_profiles(demos, cfg.n_components)
        methods = {}
        for name, f in fitted.items():
            f["model"].save(folder / f"{METHODS[name][0]}.json")
            methods[name] = {**f["score"].to_dict(), "fit_regress_seconds": f["seconds"]}
        eig = np.linalg.eigvalsh(demos.X)
        results["scenarios"][scenario] = {
            "methods": methods,
            "demo_condition_number_max": float((eig[..., -1] / eig[..., 0]).max()),
        }
        if cfg.plots:
            preds = {name: f["reproduction"][0] for name, f in fitted.items()}
            title = f"{scenario}: translational BAM of the synthetic two-arm robot"
            plot_eigenvalue_profiles(
                demos.t, demos.X, demos.t[0], preds, folder / "eigenvalues.png", title=title
            )
            plot_ellipsoid_projections(
                demos.t, demos.X, demos.t[0], preds, folder / "ellipsoids.png", title=title
            )
            plot_spd_cone(
                demos.X, preds, folder / "spd_cone.png", title=f"{scenario}: xy block in the SPD cone"
            )
    rows = _table_rows(results)
    write_json_atomic(out / "results.json", results)
    write_text_atomic(out / "results.csv", _csv(rows))
    write_text_atomic(out / "report.md", _markdown(results, rows, cfg))
    return results
