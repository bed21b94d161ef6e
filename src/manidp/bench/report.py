"""`write_report`: report.md, a self-contained report.html, the pictures and results.csv of a bench.

The input is the bench's results.json as a dict:

    {"config": {...},
     "tasks": {task: {"kind": "bam" | "brm",
                      "table1": table1_for_task(...) or null,
                      "tuning": {"scales", "val_successes", "val_trials", "chosen", ["val_tci"]} or null,
                      "methods": {method: {"successes", "trials", "msr", "ci95", "tci_mean", "tci_std",
                                           "train_seconds", "eval_seconds", "policy_dir", "eval_dir",
                                           "seeds", "success_per_seed", [other "<name>_mean"/"_std"]}},
                      "paired": {"dp_vs_manidp": {"n10", "n01", "p_value"}} or null}},
     "overall": {method: {"successes", "trials", "msr", "tci_mean", "tci_std", ...}}}

Methods are any subset of act, dp, gmr, manidp; tasks any subset of the six. In `paired`, n10
counts the seeds where DP succeeded and ManiDP failed, n01 the reverse. Everything missing is
shown as "not run"; nothing is filled in.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from manidp.bench import report_figures as figs
from manidp.bench.pipeline import chosen_cell
from manidp.bench.report_doc import Doc
from manidp.bench.report_tables import (
    METHOD_NAMES,
    METHODS,
    NOT_RUN,
    extra_metrics,
    ordered_tasks,
    paired_lines,
    paper_table2,
    table1,
    table2,
    task_name,
)
from manidp.bench.results import cell_name, grid_text, results_csv
from manidp.errors import InvalidInputError
from manidp.utils.io import prepare_output_dir, write_text_atomic
from manidp.viz.final_bme import plot_final_vs_desired


def _check(results: Any) -> dict[str, Any]:
    if not isinstance(results, dict) or not isinstance(results.get("tasks"), dict):
        raise InvalidInputError(
            "results must be a dict with a 'tasks' mapping (task -> {kind, table1, tuning, methods, "
            "paired}), "
            f"got {type(results).__name__}"
            + (f" with keys {sorted(results)}" if isinstance(results, dict) else "")
        )
    for task, entry in results["tasks"].items():
        if entry is not None and not isinstance(entry, dict):
            raise InvalidInputError(
                f"results['tasks'][{task!r}] must be a dict or null, got {type(entry).__name__}"
            )
        methods = (entry or {}).get("methods") or {}
        unknown = sorted(set(methods) - set(METHODS))
        if unknown:
            raise InvalidInputError(
                f"results['tasks'][{task!r}] has unknown methods {unknown}; expected {METHODS}"
            )
        for m, e in methods.items():
            if (
                e
                and e.get("successes") is not None
                and not 0 <= int(e["successes"]) <= int(e.get("trials") or 0)
            ):
                raise InvalidInputError(
                    f"results['tasks'][{task!r}]['methods'][{m!r}]: need 0 <= successes <= trials, got "
                    f"{e.get('successes')}/{e.get('trials')}"
                )
    return results


def _config_lines(config: dict[str, Any] | None) -> list[str]:
    if not config:
        return ["configuration: not recorded"]
    return [f"{k}: {json.dumps(v) if not isinstance(v, str) else v}" for k, v in config.items()]


def _table1_section(doc: Doc, results: dict[str, Any]) -> None:
    doc.heading("Table I: manipulability reproduction accuracy (MRA)")
    doc.para(
        "SPD-GMR (ManiDP's profile) against flat GMM-GMR on the expert BMEs (BAM for symmetric, BRM "
        "for asymmetric tasks) of the five demonstrations with the highest mean TCI. MRA = exp(-mean "
        "over steps of d^2), d the affine-invariant distance, mean ± std over the demonstrations; "
        "'leave one demo out' fits on four and scores the fifth. Flat GMR outputs outside the SPD cone "
        "are projected onto it before scoring and counted. The paper's figures are real-robot "
        "teleoperation data (DOBOT X-Trainer); ours are simulated scripted experts."
    )
    doc.table(*table1(results))
    details = []
    for task in ordered_tasks(results["tasks"]):
        t1 = (results["tasks"][task] or {}).get("table1")
        if t1:
            details.append(
                f"{task_name(task)}: {t1['kind'].upper()} of {t1['n_demos']} demonstrations "
                f"({', '.join(t1['episodes'])}; {sum(t1['episode_steps'])} steps), K = {t1['n_components']}"
                + (
                    f", largest BME condition number {t1['demo_condition_number_max']:.3g}"
                    if "demo_condition_number_max" in t1
                    else ""
                )
            )
    doc.bullets(details)


def _table2_section(doc: Doc, results: dict[str, Any]) -> None:
    doc.heading("Table II: manipulation success rate (MSR) and task compatibility (TCI)")
    doc.para(
        "MSR as successes/trials (rate) [95% Wilson interval] on the test seeds; TCI mean ± std over "
        "the episodes. DP and ManiDP share checkpoints, seeds and sampling noise."
    )
    doc.table(*table2(results))
    extra = extra_metrics(results)
    if extra:
        doc.heading("Further per-episode metrics (mean ± std)", 3)
        doc.table(*extra)
    doc.heading("DP against ManiDP on the same seeds (exact McNemar test)", 3)
    doc.bullets(paired_lines(results))
    doc.heading("The paper's Table II (real robot) for comparison", 3)
    doc.table(*paper_table2())


def _tuning_lines(results: dict[str, Any]) -> list[str]:
    lines = []
    for task in ordered_tasks(results["tasks"]):
        tuning = (results["tasks"][task] or {}).get("tuning")
        if not tuning:
            lines.append(f"{task_name(task)}: guidance scale tuning {NOT_RUN}.")
            continue
        chosen = cell_name(chosen_cell(tuning), "λ = ")
        lines.append(f"{task_name(task)}: chosen {chosen} on validation seeds ({grid_text(tuning, 'λ=')}).")
    return lines


def _task_sections(doc: Doc, results: dict[str, Any], out: Path) -> dict[str, Path]:
    written: dict[str, Path] = {}
    for task in ordered_tasks(results["tasks"]):
        entry = results["tasks"][task] or {}
        doc.heading(f"{task_name(task)} ({(entry.get('kind') or '?').upper()})")
        curves = (entry.get("table1") or {}).get("curves")
        pics = figs.profile_figures(task, curves, out, entry.get("kind") or "bme") if curves else []
        if not curves:
            doc.para(f"Fig. 4 / Fig. 5: {NOT_RUN} (no Table I curves for this task).")
        methods = entry.get("methods") or {}
        data, why = figs.fig6_data(methods, out)
        if data:
            name = f"fig6_{task}.png"
            plot_final_vs_desired(data, out / name, title=f"{task_name(task)}: final vs desired BMEs")
            caption = (
                f"Fig. 6 (like the paper's): {task_name(task)} final against desired BMEs of DP and ManiDP"
            )
            pics.append((name, caption + ", and the distribution of d^2 between them"))
        else:
            doc.para(f"Fig. 6 (final vs desired BMEs of DP and ManiDP): not drawn: {why}.")
        if entry.get("tuning"):
            pics.append(figs.sweep_figure(task, entry["tuning"], out))
        for name, caption in pics:
            doc.picture(name, caption)
            written[name.removesuffix(".png")] = out / name
        links = []
        for m in METHODS:
            e = methods.get(m)
            video = figs.first_video(figs.resolve(e.get("eval_dir"), out)) if e else None
            if video is not None:
                links.append(
                    (f"{METHOD_NAMES[m]}: {video.name}", os.path.relpath(video.resolve(), out.resolve()))
                )
        if links:
            doc.para("Videos (first recorded test episode of each method):")
            doc.links(links)
        else:
            doc.para("Videos: none recorded in the methods' eval folders.")
    return written


def write_report(results: dict[str, Any], out: str | Path) -> dict[str, Path]:
    """Write report.md, report.html (pictures inline as data URIs, videos linked by relative path),
    the PNG pictures and, if the folder has none, results.csv, into `out`; every file atomically.
    Returns name -> path of what was written ("report_md", "report_html", "results_csv" when
    written here, and one entry per picture, e.g. "fig5_towel_hanging")."""
    results = _check(results)
    out = prepare_output_dir(out, "report folder")
    doc = Doc(out, "ManiDP benchmark: Tables I and II")
    doc.bullets(_config_lines(results.get("config")))
    _table1_section(doc, results)
    _table2_section(doc, results)
    doc.heading("Guidance scale (λ) chosen on validation seeds", 3)
    doc.bullets(_tuning_lines(results))
    written = _task_sections(doc, results, out)
    written["report_md"] = write_text_atomic(out / "report.md", doc.markdown())
    written["report_html"] = write_text_atomic(out / "report.html", doc.html())
    if not (out / "results.csv").exists():
        written["results_csv"] = write_text_atomic(out / "results.csv", results_csv(results))
    return written
