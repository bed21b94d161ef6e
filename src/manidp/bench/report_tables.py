"""Table I, Table II and the paired tests of a bench's results, laid out like the paper's, with the
paper's own figures beside them. Cells are strings; a part that is missing (null) reads "not run".

MSR cells read `k/n (p%) [lo-hi%]` with the 95% Wilson interval computed from k and n by
`manidp.eval.stats.wilson_interval`; TCI cells `mean ± std` to 3 decimals (std over episodes, as
recorded; the capacity TCI saturates near 1, so 2 decimals would hide differences).
"""

from __future__ import annotations

from typing import Any

from manidp.eval.stats import wilson_interval

NOT_RUN = "not run"
METHODS = ("act", "dp", "gmr", "manidp")
METHOD_NAMES = {"act": "ACT", "dp": "DP", "gmr": "GMM-GMR", "manidp": "ManiDP"}
TASKS = ("plate_wiping", "plug_removal", "water_pouring", "box_lifting", "towel_hanging", "charger_plugging")
"""Table II's row order in the paper."""
TABLE1_TASKS = ("plate_wiping", "towel_hanging")
"""The paper's Table I tasks; always shown (as "not run" when absent)."""
TABLE1_METHODS = (("GMM-GMR", "GMM-GMR"), ("SPD-GMR", "ManiDP (SPD-GMR)"))

PAPER_MRA = {
    ("GMM-GMR", "plate_wiping"): (0.58, 0.02),
    ("GMM-GMR", "towel_hanging"): (0.65, 0.03),
    ("SPD-GMR", "plate_wiping"): (0.91, 0.01),
    ("SPD-GMR", "towel_hanging"): (0.93, 0.04),
}
"""Table I of the paper: MRA mean ± std over five real-robot demonstrations (DOBOT X-Trainer)."""
_PAPER_ROWS = {  # per task, in METHODS order (ACT, DP, GMM-GMR, ManiDP): (successes of 50, TCI mean, std)
    "plate_wiping": ((28, 0.53, 0.02), (29, 0.57, 0.05), (15, 0.45, 0.03), (44, 0.93, 0.01)),
    "plug_removal": ((21, 0.45, 0.08), (23, 0.47, 0.02), (11, 0.42, 0.01), (40, 0.94, 0.02)),
    "water_pouring": ((38, 0.62, 0.03), (39, 0.63, 0.06), (20, 0.48, 0.02), (47, 0.95, 0.01)),
    "box_lifting": ((31, 0.55, 0.09), (31, 0.53, 0.04), (15, 0.38, 0.07), (45, 0.89, 0.05)),
    "towel_hanging": ((25, 0.50, 0.05), (27, 0.52, 0.01), (13, 0.39, 0.03), (41, 0.91, 0.04)),
    "charger_plugging": ((17, 0.45, 0.03), (20, 0.48, 0.06), (8, 0.28, 0.01), (38, 0.87, 0.07)),
}
PAPER_TABLE2 = {t: dict(zip(METHODS, row, strict=True)) for t, row in _PAPER_ROWS.items()}
"""Table II of the paper: successes of 50 real-robot trials and TCI mean ± std per task and method."""
PAPER_OVERALL = dict(
    zip(
        METHODS,
        ((53.33, 0.51, 0.05), (56.33, 0.53, 0.04), (27.33, 0.40, 0.03), (85.00, 0.92, 0.03)),
        strict=True,
    )
)
"""The paper's overall row: MSR in percent and TCI mean ± std."""


def task_name(task: str) -> str:
    return task.replace("_", " ").capitalize()


def ordered_tasks(tasks: Any) -> list[str]:
    """The paper's order first, then any other task names alphabetically."""
    return [t for t in TASKS if t in tasks] + sorted(t for t in tasks if t not in TASKS)


def msr_cell(entry: dict[str, Any] | None) -> str:
    """`k/n (p%) [lo-hi%]` from successes and trials; `p%` when only the rate is known."""
    if not entry:
        return NOT_RUN
    k, n = entry.get("successes"), entry.get("trials")
    if k is None or n is None:
        return NOT_RUN if entry.get("msr") is None else f"{100 * entry['msr']:.1f}%"
    ci = wilson_interval(int(k), int(n))
    return f"{int(k)}/{int(n)} ({100 * ci.rate:.0f}%) [{100 * ci.low:.0f}-{100 * ci.high:.0f}%]"


def mean_std_cell(entry: dict[str, Any] | None, key: str, digits: int = 2) -> str:
    """`mean ± std` of entry[key + "_mean"], entry[key + "_std"] (the std may be missing)."""
    if not entry or entry.get(f"{key}_mean") is None:
        return NOT_RUN
    mean, std = entry[f"{key}_mean"], entry.get(f"{key}_std")
    return f"{mean:.{digits}f}" + ("" if std is None else f" ± {std:.{digits}f}")


def _score_cell(score: dict[str, Any] | None, key: str) -> str:
    if not score:
        return NOT_RUN
    if key == "mra":
        return f"{score['mra_mean']:.4f} ± {score['mra_std']:.4f}"
    bad, n = score["non_spd_steps"], score["n_steps"]
    return f"{bad}/{n} ({100 * bad / n:.1f}%)"


def table1(results: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Header and rows: one column per (method, task) as the paper; rows are MRA in sample, MRA
    leave-one-demonstration-out, the reproduced steps outside the SPD cone and the paper's MRA."""
    tasks = results.get("tasks", {})
    others = ordered_tasks({t for t, v in tasks.items() if (v or {}).get("table1")} - set(TABLE1_TASKS))
    shown = [*TABLE1_TASKS, *others]  # the paper's two tasks first
    cols = [(m, label, t) for m, label in TABLE1_METHODS for t in shown]
    header = ["metric"] + [f"{label}: {task_name(t)}" for _, label, t in cols]
    part = lambda m, t, p: ((tasks.get(t) or {}).get("table1") or {}).get("methods", {}).get(m, {}).get(p)  # noqa: E731
    rows = [
        ["MRA, in sample"] + [_score_cell(part(m, t, "in_sample"), "mra") for m, _, t in cols],
        ["MRA, leave one demo out"] + [_score_cell(part(m, t, "leave_one_out"), "mra") for m, _, t in cols],
        ["outside SPD cone (in sample)"] + [_score_cell(part(m, t, "in_sample"), "cone") for m, _, t in cols],
        ["outside SPD cone (left out)"]
        + [_score_cell(part(m, t, "leave_one_out"), "cone") for m, _, t in cols],
        ["paper (real robot)"]
        + [
            f"{PAPER_MRA[(m, t)][0]:.2f} ± {PAPER_MRA[(m, t)][1]:.2f}" if (m, t) in PAPER_MRA else "-"
            for m, _, t in cols
        ],
    ]
    return header, rows


def table2(results: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Rows per task and the overall row; per method an MSR and a TCI column (the paper's order)."""
    tasks = results.get("tasks", {})
    header = ["task"]
    for m in METHODS:
        header += [f"{METHOD_NAMES[m]} MSR", f"{METHOD_NAMES[m]} TCI"]
    rows = []
    for t in ordered_tasks(tasks):
        methods = (tasks[t] or {}).get("methods") or {}
        row = [task_name(t)]
        for m in METHODS:
            row += [msr_cell(methods.get(m)), mean_std_cell(methods.get(m), "tci", 3)]
        rows.append(row)
    overall = results.get("overall") or {}
    row = ["Overall"]
    for m in METHODS:
        row += [msr_cell(overall.get(m)), mean_std_cell(overall.get(m), "tci", 3)]
    rows.append(row)
    return header, rows


def paper_table2() -> tuple[list[str], list[list[str]]]:
    header = ["task (paper, 50 real trials)"]
    for m in METHODS:
        header += [f"{METHOD_NAMES[m]} MSR", f"{METHOD_NAMES[m]} TCI"]
    rows = []
    for t in TASKS:
        row = [task_name(t)]
        for m in METHODS:
            k, mean, std = PAPER_TABLE2[t][m]
            row += [f"{k}/50 ({2 * k}%)", f"{mean:.2f} ± {std:.2f}"]
        rows.append(row)
    row = ["Overall"]
    for m in METHODS:
        msr, mean, std = PAPER_OVERALL[m]
        row += [f"{msr:.2f}%", f"{mean:.2f} ± {std:.2f}"]
    rows.append(row)
    return header, rows


def extra_metrics(results: dict[str, Any]) -> tuple[list[str], list[list[str]]] | None:
    """Any further per-method `<name>_mean` (with `<name>_std`) metrics beside TCI, e.g. capacity
    margins or the normalised TCI, as one table (None when there are none)."""
    tasks = results.get("tasks", {})
    names = sorted(
        {
            k.removesuffix("_mean")
            for v in tasks.values()
            for e in ((v or {}).get("methods") or {}).values()
            for k in (e or {})
            if k.endswith("_mean") and k != "tci_mean" and isinstance(e[k], int | float)
        }
    )
    if not names:
        return None
    header = ["task", "method", *names]
    rows = []
    for t in ordered_tasks(tasks):
        for m, e in sorted(((tasks[t] or {}).get("methods") or {}).items()):
            rows.append([task_name(t), METHOD_NAMES.get(m, m)] + [mean_std_cell(e, n, 3) for n in names])
    return header, rows


def paired_lines(results: dict[str, Any]) -> list[str]:
    """One sentence per task on the exact McNemar test of DP against ManiDP on the same seeds."""
    lines = []
    for t in ordered_tasks(results.get("tasks", {})):
        paired = ((results["tasks"][t] or {}).get("paired") or {}).get("dp_vs_manidp")
        if not paired:
            lines.append(f"{task_name(t)}: {NOT_RUN} (DP and ManiDP on the same seeds are needed).")
            continue
        n10, n01, p = int(paired["n10"]), int(paired["n01"]), float(paired["p_value"])
        verdict = (
            "significant at the 5% level"
            if p < 0.05
            else "NOT significant at the 5% level: these seeds do not show a difference between DP and ManiDP"
        )
        lines.append(
            f"{task_name(t)}: {n10} episodes where only DP succeeded, {n01} where only ManiDP succeeded; "
            f"exact McNemar p = {p:.3g}, {verdict}."
        )
    return lines
