"""Checks of a bench output folder against the run about to use it, made before any work.

Every stage folder that already holds a record is checked against the settings this run would
give it (`manidp.bench.stage.check_stage`: other settings are refused), and a finished stage
against what it recorded about its inputs and outputs:

- demonstrations: the episode files their record lists (names and a SHA-256 fingerprint) must
  still be there, unchanged; a file deleted, replaced or added is refused, never trained on
  quietly;
- profile, training and GMM-GMR fits: they must have been made from the demonstrations the
  folder holds now (their records carry the demos' fingerprint), and a finished training or fit
  must still have its `policy/`.

Each refusal is a ResumeError naming the folder and what to do; nothing has been computed or
written when it is raised.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from manidp.bench.jobs import demos_inputs
from manidp.bench.stage import check_stage
from manidp.errors import ResumeError


def check_run(plan: Any, nets: tuple[str, ...]) -> None:
    """Refuse (ResumeError) when any stage folder of `plan.out` does not fit this run."""
    from manidp.bench.pipeline import cell_label, chosen_cell, tune_cells

    cfg = plan.cfg
    for t in cfg.tasks:
        demos = check_demos(plan, t)
        check_built(plan, t, nets, demos)
        for m in cfg.methods:
            if m != "manidp":
                _, deps = plan.policy(t, m)
                _check_eval(plan, plan.eval_dir(t, m), t, deps, cfg.test_seed, cfg.trials, m, cfg.videos)
        if "manidp" not in cfg.methods:
            continue
        for c in tune_cells(cfg):
            _, deps = plan.policy(t, "manidp", c[1], c[0])
            _check_eval(plan, plan.cell_dir(t, c), t, deps, cfg.val_seed, cfg.val_trials, cell_label(c), 0)
        tuned = check_stage(plan.tune_dir(t), "tuning", plan.tune_settings(t))
        if tuned is not None:
            setting, scale = chosen_cell(tuned["result"])
            _, deps = plan.policy(t, "manidp", scale, setting)
            folder = plan.eval_dir(t, "manidp")
            _check_eval(plan, folder, t, deps, cfg.test_seed, cfg.trials, "manidp", cfg.videos)


def check_demos(plan: Any, task: str) -> str | None:
    """The fingerprint of a finished demos stage's files (None when it has not finished); a folder
    that no longer holds the files its record lists is refused."""
    folder = plan.demos_dir(task)
    record = check_stage(folder, "demos", plan.demos_settings(task))
    if record is None:
        return None
    result, now = record.get("result") or {}, demos_inputs(folder)
    listed = result.get("files")
    if listed is None:  # a record of an earlier version: only the count is known
        if len(now["files"]) == int(result.get("episodes", -1)):
            return now["fingerprint"]
        detail = "the count differs"
    elif now["fingerprint"] == result.get("fingerprint"):
        return now["fingerprint"]
    else:
        missing = sorted(set(listed) - set(now["files"]))
        added = sorted(set(now["files"]) - set(listed))
        parts = [
            f"{what} {_some(names)}"
            for what, names in (("missing", missing), ("not recorded", added))
            if names
        ]
        detail = "; ".join(parts) or "files changed since they were recorded"
    raise ResumeError(
        f"{folder}: its stage record lists {result.get('episodes')} demonstrations, the folder holds "
        f"{len(now['files'])} ({detail}); restore them, or delete {folder} and the stages after it to "
        "record them anew"
    )


def _some(names: list[str]) -> str:
    """The first three names, then '...'."""
    return ", ".join(names[:3]) + (" ..." if len(names) > 3 else "")


def check_built(plan: Any, task: str, nets: tuple[str, ...], demos: str | None) -> None:
    """The task's finished profile, trainings and fits were made from the demonstrations with
    fingerprint `demos` (when known), and the trainings and fits still have their policy/."""
    stages = [
        (plan.profile_dir(task, o), "profile", plan.profile_settings(task, o)) for o in plan.objectives()
    ]
    stages += [
        (plan.train_dir(task, n), "gmr" if n == "gmr" else "train", plan.train_settings(task, n))
        for n in nets
    ]
    for folder, stage, settings in stages:
        record = check_stage(folder, stage, settings)
        if record is None:
            continue
        made_from = (record.get("result") or {}).get("demos_fingerprint")
        if demos is not None and made_from is not None and made_from != demos:
            raise ResumeError(
                f"{folder} was made from other demonstrations than {plan.demos_dir(task)} holds now; "
                f"delete {folder} (and the stages after it) to redo it"
            )
        if stage != "profile" and not (Path(folder) / "policy" / "config.json").is_file():
            raise ResumeError(
                f"{folder}/policy is missing, though its {stage} stage finished; delete {folder} "
                "(and the evaluations after it) to redo it"
            )
        if stage == "profile" and not (Path(folder) / "profile.json").is_file():
            raise ResumeError(
                f"{Path(folder) / 'profile.json'} is missing, though its profile stage finished; delete "
                f"{folder} to redo it"
            )


def _check_eval(
    plan: Any, folder: Path, task: str, deps: dict, seed_base: int, episodes: int, label: str, videos: int
) -> None:
    """An evaluation's merged record and its chunks' records fit this run's settings."""
    from manidp.bench.pipeline import chunk_stages

    check_stage(folder, "evaluation", plan.eval_settings(task, deps, seed_base, episodes, label))
    for chunk, settings in chunk_stages(plan, folder, task, deps, seed_base, episodes, label, videos):
        check_stage(chunk, "eval", settings)
