"""The methods an earlier run left in a bench folder, kept in its results.

A run with fewer methods into a finished folder (e.g. `--methods gmr` after the full preset) must
not replace results.json with a smaller one: when the folder's bench_config.json records the same
settings apart from the methods, the results report the union of both runs' methods, the earlier
ones from their finished evaluation records (nothing is recomputed for them).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from manidp.bench.config import METHODS, BenchConfig
from manidp.bench.stage import check_stage
from manidp.errors import ManidpError
from manidp.utils.io import read_json

IGNORED = ("workers", "threads", "ray", "methods")
"""bench_config.json keys that may differ between the runs whose results are merged."""


def reported_config(cfg: BenchConfig, config_file: Path) -> BenchConfig:
    """`cfg` with the methods of the earlier run recorded in `config_file` added (in METHODS
    order) when its other settings equal `cfg`'s; else `cfg` itself."""
    if not config_file.is_file():
        return cfg
    try:
        prior = BenchConfig.from_dict(read_json(config_file, "bench settings"))
    except (ManidpError, TypeError, AttributeError):
        return cfg  # an unreadable record is informative only: this run's settings stand
    same = {k: v for k, v in prior.to_dict().items() if k not in IGNORED}
    if same != {k: v for k, v in cfg.to_dict().items() if k not in IGNORED}:
        return cfg
    methods = tuple(m for m in METHODS if m in prior.methods or m in cfg.methods)
    return cfg.with_changes(methods=methods)


def finished_evaluations(
    plan: Any, methods: list[str], evals: dict[str, dict[str, dict]], tuned: dict[str, dict]
) -> list[str]:
    """Add to `evals` (task -> method -> record) and `tuned` the finished test evaluations of
    `methods` (run earlier, not by this run); the methods found finished on every task."""
    from manidp.bench.pipeline import PAPER, chosen_cell, merged_files_ok

    cfg, found = plan.cfg, []
    for m in methods:
        records, tunings = {}, {}
        for t in cfg.tasks:
            try:
                setting, scale = PAPER, None
                if m == "manidp":
                    tunings[t] = check_stage(plan.tune_dir(t), "tuning", plan.tune_settings(t))
                    if tunings[t] is None:
                        break
                    setting, scale = chosen_cell(tunings[t]["result"])
                _, deps = plan.policy(t, m, scale, setting)
                settings = plan.eval_settings(t, deps, cfg.test_seed, cfg.trials, m)
                record = check_stage(plan.eval_dir(t, m), "evaluation", settings)
            except ManidpError:
                break
            if record is None or not merged_files_ok(plan.eval_dir(t, m)):
                break
            records[t] = record
        else:
            for t in cfg.tasks:
                evals[t][m] = records[t]
            tuned.update({t: r for t, r in tunings.items() if r is not None})
            found.append(m)
    return found
