"""results.json / results.csv of a bench run, and the table printed at its end.

Schema (the report reads these keys):

    {"config": BenchConfig.to_dict() without the run-time keys (workers, ray),
     "tasks": {task: {"kind": "bam" | "brm",
                      "table1": manidp.bench.report.table1_for_task(...) or null,
                      "tuning": {"scales", "val_successes", "val_trials", "chosen", ...} or null,
                      "methods": {method: {"successes", "trials", "msr", "ci95": [lo, hi], "tci_mean",
                                           "tci_std", "bme_distance_mean", "train_seconds",
                                           "eval_seconds", "policy_dir", "eval_dir", "seeds",
                                           "success_per_seed"}},
                      "paired": {"dp_vs_manidp": {"n10", "n01", "p_value"}} (both methods run)}},
     "overall": {method: {"successes", "trials", "msr", "ci95", "tci_mean"}}}

Paths are relative to the output folder. ci95 is the Wilson score interval; the paired test is
the exact McNemar test on the same test seeds (n10: DP succeeded and ManiDP failed, n01 the
reverse). The *_seconds fields are the wall times the stages recorded when they ran; everything
else is a function of the settings, checkpoints and seeds (the same ones give the same file).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from manidp.bench.pipeline import PAPER, chosen_cell
from manidp.errors import FileFormatError
from manidp.eval.stats import mcnemar_exact, wilson_interval
from manidp.utils.io import read_json, write_json_atomic, write_text_atomic

RUNTIME_KEYS = ("workers", "threads", "ray")
CSV_FIELDS = (
    "task", "kind", "method", "successes", "trials", "msr", "ci95_low", "ci95_high", "tci_mean", "tci_std",
    "bme_distance_mean", "capacity_margin_min_mean", "tci_normalized_mean", "chosen_scale", "chosen_setting",
    "train_seconds", "eval_seconds", "policy_dir", "eval_dir",
)  # fmt: skip


def _table1(plan: Any, task: str) -> dict[str, Any]:
    """Table I of one task: SPD-GMR against flat GMM-GMR on the expert BMEs of its demonstrations
    (`manidp.bench.table1.table1_for_task`, the same 5 demonstrations as the profile)."""
    from manidp.bench.table1 import table1_for_task

    path = plan.task_dir(task) / "table1.json"  # computed once: its timings would differ on a rerun
    settings = plan.profile_settings(task)
    if path.exists():
        try:
            stored = read_json(path, "Table I")
        except FileFormatError:
            stored = None  # a damaged file (e.g. truncated) is computed again and replaced
        if isinstance(stored, dict) and stored.get("settings") == settings and "table1" in stored:
            return stored["table1"]
    table = table1_for_task(
        plan.demos_dir(task), plan.cfg.kind(task), plan.cfg.profile_components, select=plan.cfg.profile_select
    )
    table["demos_dir"] = _rel(plan.demos_dir(task), plan.out)  # relative, as every path of the results
    write_json_atomic(path, {"settings": settings, "table1": table})
    return table


TASK_COLUMNS = (
    "capacity_margin_min_mean",
    "capacity_margin_min_std",
    "capacity_margin_mean",
    "capacity_margin_std",
    "tci_normalized_mean",
    "tci_normalized_std",
)
"""The columns beside the capped TCI (issue 13): the uncapped capacity margin over the steps
where the task pushes (its minimum and mean) and the paper's normalised TCI, from summary.json."""


def _task_columns(eval_dir: Path) -> dict[str, float | None]:
    """TASK_COLUMNS of an evaluation's summary.json (None where it has none: older evaluations)."""
    path = Path(eval_dir) / "summary.json"
    summary = read_json(path, "evaluation summary") if path.exists() else {}
    if not isinstance(summary, dict):
        raise FileFormatError(f"{path} is not an evaluation summary (a JSON object expected)")
    return {k: summary.get(k) for k in TASK_COLUMNS}


def _rel(path: Path, root: Path) -> str:
    return str(Path(path).relative_to(root))


def cell_name(cell: tuple[str, float], lam: str = "lambda ") -> str:
    """'lambda 0.5' for the paper's guidance, 'tweedie_late lambda 0.1' for a grid setting."""
    name, scale = cell
    return f"{lam}{scale:g}" if name == PAPER or scale == 0 else f"{name} {lam}{scale:g}"


def grid_text(tuning: dict[str, Any], lam: str = "lambda ") -> str:
    """Every cell of a tuning record with its validation successes: 'lambda 0: 3/10, ...'."""
    cells = tuning.get("grid") or [
        {"setting": PAPER, "scale": s, "successes": k}
        for s, k in zip(tuning["scales"], tuning["val_successes"], strict=True)
    ]
    return ", ".join(
        f"{cell_name((c['setting'], c['scale']), lam)}: {c['successes']}/{tuning['val_trials']}"
        for c in cells
    )


def build_results(plan: Any, evals: dict[str, dict[str, dict]], tuned: dict[str, dict]) -> dict[str, Any]:
    """The results dict from the merged evaluation records and the tuning records."""
    from manidp.bench.stage import read_stage

    cfg, root = plan.cfg, plan.out
    config = {k: v for k, v in cfg.to_dict().items() if k not in RUNTIME_KEYS}
    tasks: dict[str, Any] = {}
    totals: dict[str, dict[str, Any]] = {m: {"successes": 0, "trials": 0, "tci": []} for m in cfg.methods}
    for t in cfg.tasks:
        methods = {}
        for m in cfg.methods:
            record = evals[t][m]["result"]
            net = {"manidp": "dp"}.get(m, m)
            train_record = read_stage(plan.train_dir(t, net))
            k, n = int(record["successes"]), int(record["episodes"])
            ci = wilson_interval(k, n)
            methods[m] = {
                "successes": k,
                "trials": n,
                "msr": record["msr"],
                "ci95": [ci.low, ci.high],
                "tci_mean": record["tci_mean"],
                "tci_std": record["tci_std"],
                "bme_distance_mean": record["bme_distance_mean"],
                "train_seconds": None if train_record is None else train_record.get("seconds"),
                "eval_seconds": record["eval_seconds"],
                "policy_dir": _rel(plan.train_dir(t, net) / "policy", root),
                "eval_dir": _rel(plan.eval_dir(t, m), root),
                "seeds": record["seeds"],
                "success_per_seed": record["success_per_seed"],
            }
            methods[m] |= _task_columns(plan.eval_dir(t, m))
            if m == "manidp":
                methods[m]["guidance_setting"], methods[m]["scale"] = chosen_cell(tuned[t]["result"])
            totals[m]["successes"] += k
            totals[m]["trials"] += n
            totals[m]["tci"] += [record["tci_mean"]] * n
        entry: dict[str, Any] = {
            "kind": cfg.kind(t),
            "table1": _table1(plan, t),
            "tuning": tuned[t]["result"] if t in tuned else None,
            "methods": methods,
            "paired": {},
        }
        if "dp" in methods and "manidp" in methods:
            test = mcnemar_exact(methods["dp"]["success_per_seed"], methods["manidp"]["success_per_seed"])
            entry["paired"]["dp_vs_manidp"] = {
                "n10": test.only_a,
                "n01": test.only_b,
                "p_value": test.p_value,
                "significant_at_0.05": test.significant,
            }
        tasks[t] = entry
    overall = {}
    for m, tot in totals.items():
        ci = wilson_interval(tot["successes"], tot["trials"])
        overall[m] = {
            "successes": tot["successes"],
            "trials": tot["trials"],
            "msr": tot["successes"] / tot["trials"],
            "ci95": [ci.low, ci.high],
            "tci_mean": sum(tot["tci"]) / len(tot["tci"]),
        }
    return {"config": config, "tasks": tasks, "overall": overall}


def results_csv(results: dict[str, Any]) -> str:
    """results.csv, the one writer of it (the bench's and the report's): one row per task and
    method that was run (tasks in Table II's order, methods in METHODS order), then the overall
    rows (task "overall"). Missing values are empty cells, never filled in."""
    from manidp.bench.report_tables import METHODS, ordered_tasks

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    tasks = results.get("tasks") or {}
    for t in ordered_tasks(tasks):
        entry = tasks[t] or {}
        methods = entry.get("methods") or {}
        for m in (m for m in METHODS if methods.get(m)):
            r = methods[m]
            row = {k: r.get(k) for k in CSV_FIELDS if k in r}
            row |= {"task": t, "kind": entry.get("kind"), "method": m, "chosen_scale": r.get("scale")}
            row |= {"chosen_setting": r.get("guidance_setting")}
            writer.writerow(row | _rate_cells(r))
    for m, r in (results.get("overall") or {}).items():
        writer.writerow({"task": "overall", "method": m, **_rate_cells(r)})
    return buf.getvalue()


def _rate_cells(r: dict[str, Any]) -> dict[str, Any]:
    """The CSV cells a task row and an overall row share: MSR, its interval and the mean TCI."""
    ci = r.get("ci95") or [None, None]
    return {
        "successes": r.get("successes"),
        "trials": r.get("trials"),
        "msr": r.get("msr"),
        "ci95_low": ci[0],
        "ci95_high": ci[1],
        "tci_mean": r.get("tci_mean"),
    }


def write_results(results: dict[str, Any], out: str | Path) -> list[Path]:
    """OUT/results.json and OUT/results.csv (atomic), then the report (report.md / report.html) when
    `manidp.bench.report.write_report` exists; the files written."""
    out = Path(out)
    written = [
        write_json_atomic(out / "results.json", results),
        write_text_atomic(out / "results.csv", results_csv(results)),
    ]
    try:
        from manidp.bench.report import write_report
    except ImportError:
        return written
    extra = write_report(results, out)
    if isinstance(extra, list | tuple):
        written += [Path(p) for p in extra]
    return written


def format_table(results: dict[str, Any]) -> str:
    """Table II as text: per task and method MSR k/n with its 95 % interval and TCI mean ± std, the
    chosen lambda, the paired DP-vs-ManiDP test, and the overall row."""
    methods = list(results["overall"])
    lines = []
    head = f"{'task':18s}" + "".join(f"{m:>26s}" for m in methods)
    lines += [head, "-" * len(head)]
    for t, entry in results["tasks"].items():
        cells = []
        for m in methods:
            r = entry["methods"][m]
            cells.append(f"{r['successes']}/{r['trials']} [{r['ci95'][0]:.2f},{r['ci95'][1]:.2f}]".rjust(26))
        lines.append(f"{t:18s}" + "".join(cells))
        tci = "".join(
            (f"TCI {r['tci_mean']:.3f}±{r['tci_std']:.3f}" if r["tci_std"] is not None else "").rjust(26)
            for r in (entry["methods"][m] for m in methods)
        )
        lines.append(f"{'':18s}" + tci)
        margin = "".join(
            (
                f"margin {r['capacity_margin_min_mean']:.3f}"
                if r.get("capacity_margin_min_mean") is not None
                else ""
            ).rjust(26)
            for r in (entry["methods"][m] for m in methods)
        )
        if margin.strip():
            lines.append(f"{'':18s}" + margin)
        notes = []
        if entry["tuning"] is not None:
            tu = entry["tuning"]
            setting, scale = chosen_cell(tu)
            notes.append(f"{cell_name((setting, scale))} chosen on validation ({grid_text(tu, 'lambda ')})")
        paired = entry["paired"].get("dp_vs_manidp")
        if paired is not None:
            verdict = "significant" if paired["p_value"] < 0.05 else "not significant"
            notes.append(
                f"DP vs ManiDP paired: DP only {paired['n10']}, ManiDP only {paired['n01']}, "
                f"exact McNemar p = {paired['p_value']:.3f} ({verdict} at 0.05)"
            )
        lines += [f"{'':18s}{n}" for n in notes]
    cells = "".join(
        f"{r['successes']}/{r['trials']} [{r['ci95'][0]:.2f},{r['ci95'][1]:.2f}]".rjust(26)
        for r in results["overall"].values()
    )
    lines += ["-" * len(head), f"{'overall':18s}" + cells]
    return "\n".join(lines)
