"""The benchmark's stages, in order, over every task (`manidp bench`).

    OUT/bench_config.json                 the settings of what results.json reports (written once a
                                          run has finished; each stage checks its own settings in
                                          its stage.json)
    OUT/<task>/demos/                     episode_*.hdf5, summary.json   (demonstrations)
    OUT/<task>/profile/                   profile.json, fit_summary.json (expert SPD-GMR profile)
    OUT/<task>/train/{dp,act}/            checkpoint/, policy/, metrics.jsonl
    OUT/<task>/train/gmr/                 policy/, fit_summary.json
    OUT/<task>/profile_torque_bme/        the torque-aware objective's profile (when the grid has it)
    OUT/<task>/tune/scale_<l>/seeds_A-B/  ManiDP (DP at l = 0) on the validation seeds
    OUT/<task>/tune/<name>/scale_<l>/     a further guidance setting of the grid (`guidance_grid`)
    OUT/<task>/tune/stage.json            validation successes per cell and the chosen one
    OUT/<task>/eval/<method>/seeds_A-B/   one evaluation chunk (episodes.jsonl, summary.json)
    OUT/<task>/eval/<method>/             the chunks' records merged: episodes.jsonl, summary.json,
                                          summary.png; videos/ in the first chunk
    OUT/results.json, results.csv         `manidp.bench.results`

Batches of independent jobs run through the executor: demonstrations of every task; then the
profiles, GMM-GMR fits and network trainings (DP, shared by DP and ManiDP, and ACT) of every
task; then the validation chunks of every scale and the test chunks of DP, ACT and GMM-GMR; then
ManiDP's test chunks at each task's chosen lambda. Every stage is skipped when it has finished
with the same settings and resumed when it was interrupted.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from manidp.bench import jobs
from manidp.bench.config import BenchConfig
from manidp.bench.executor import Job, LocalExecutor, RayExecutor, make_executor
from manidp.bench.stage import check_stage, finish_stage, read_stage, start_stage
from manidp.data.expert_profile import DEFAULT_SHIFT, DEFAULT_SOURCE
from manidp.errors import FileFormatError, InvalidInputError
from manidp.eval.policy_eval import load_records, plot_summary, summarize
from manidp.sim import TASK_VERSION
from manidp.sim.tasks import TASKS
from manidp.utils.io import prepare_output_dir, read_json, rewrite_lines, write_json_atomic

CONFIG_FILE = "bench_config.json"


PAPER = "paper"
"""The name of the paper's guidance (`BenchConfig.scales` with `guidance_variant`) in the grid."""

Cell = tuple[str, float]
"""One cell of ManiDP's validation grid: (guidance setting name, lambda)."""


def scale_name(scale: float) -> str:
    """Folder name of a guidance scale: 0.5 -> 'scale_0.5'."""
    return f"scale_{scale:g}"


def tune_cells(cfg: BenchConfig) -> list[Cell]:
    """ManiDP's validation grid: the paper's guidance at `cfg.scales` (lambda 0 is DP), then each
    setting of `cfg.guidance_grid` at its own scales."""
    return [(PAPER, s) for s in cfg.scales] + [(g.name, s) for g in cfg.guidance_grid for s in g.scales]


def cell_label(cell: Cell) -> str:
    name, scale = cell
    return f"val-{scale_name(scale)}" if name == PAPER else f"val-{name}-{scale_name(scale)}"


def chosen_cell(tuning: dict[str, Any]) -> Cell:
    """The (setting, lambda) a tuning record chose (records before the grid: the paper's)."""
    return tuning.get("chosen_setting", PAPER), float(tuning["chosen"])


class Plan:
    """Folders and stage settings of one bench run. A stage's settings contain those of the stages
    it reads, so redoing an input with other settings makes every stage after it refuse."""

    def __init__(self, cfg: BenchConfig, out: Path) -> None:
        self.cfg, self.out = cfg, Path(out)

    # ----------------------------------------------------------- folders
    def task_dir(self, task: str) -> Path:
        return self.out / task

    def demos_dir(self, task: str) -> Path:
        return self.task_dir(task) / "demos"

    def profile_dir(self, task: str, objective: str = "bme") -> Path:
        return self.task_dir(task) / ("profile" if objective == "bme" else f"profile_{objective}")

    def profile_path(self, task: str, objective: str = "bme") -> Path:
        return self.profile_dir(task, objective) / "profile.json"

    def objectives(self) -> tuple[str, ...]:
        """The profiles' objectives this run needs: the BME's, and the grid's others for ManiDP."""
        extra = [g.objective for g in self.cfg.guidance_grid] if "manidp" in self.cfg.methods else []
        return ("bme", *sorted({o for o in extra if o != "bme"}))

    def setting(self, name: str):
        """The `GuidanceSetting` of a grid name (None for the paper's)."""
        if name == PAPER:
            return None
        for g in self.cfg.guidance_grid:
            if g.name == name:
                return g
        raise InvalidInputError(f"no guidance setting {name!r} in this run's grid")

    def cell_dir(self, task: str, cell: Cell) -> Path:
        name, scale = cell
        base = self.tune_dir(task) if name == PAPER else self.tune_dir(task) / name
        return base / scale_name(scale)

    def train_dir(self, task: str, net: str) -> Path:
        return self.task_dir(task) / "train" / net

    def tune_dir(self, task: str) -> Path:
        return self.task_dir(task) / "tune"

    def eval_dir(self, task: str, method: str) -> Path:
        return self.task_dir(task) / "eval" / method

    # ----------------------------------------------------------- settings
    def demos_settings(self, task: str) -> dict[str, Any]:
        # the task version: a folder made on other tasks (v0) is refused, not silently mixed in;
        # "done" recordings' record as before `length` existed
        extra = {} if self.cfg.demo_length == "done" else {"length": self.cfg.demo_length}
        return {
            "task": task,
            "task_version": TASK_VERSION,
            "n": self.cfg.n_demos,
            "posture": self.cfg.demo_posture,
            **extra,
            "base_seed": 0,
        }

    def profile_settings(self, task: str, objective: str = "bme") -> dict[str, Any]:
        extra = {} if objective == "bme" else {"objective": objective}  # the BME's record as before
        return {
            **extra,
            "demos": self.demos_settings(task),
            "kind": self.cfg.kind(task),
            "robot": jobs.ROBOT,
            "select": self.cfg.profile_select,
            "components": self.cfg.profile_components,
            # explicit, so a later change of the library's default is a settings change, not silent
            "source": DEFAULT_SOURCE if self.cfg.profile_source is None else self.cfg.profile_source,
            "shift": DEFAULT_SHIFT if self.cfg.profile_shift is None else self.cfg.profile_shift,
        }

    def train_settings(self, task: str, net: str) -> dict[str, Any]:
        if net == "gmr":
            return {"demos": self.demos_settings(task), "components": self.cfg.gmr_components}
        s = self.cfg.dp if net == "dp" else self.cfg.act
        return {
            "demos": self.demos_settings(task),
            "policy": net,
            "preset": self.cfg.network_preset,
            "device": self.cfg.device,
            "steps": s.steps,
            "batch_size": s.batch_size,
            "lr": s.lr,
            "warmup_steps": s.warmup_steps,
            "checkpoint_every": s.checkpoint_every,
            "policy_overrides": s.policy_overrides,
            "seed": self.cfg.train_seed,
            "kind": self.cfg.kind(task),
        }

    def policy(
        self, task: str, method: str, scale: float | None = None, setting: str = PAPER
    ) -> tuple[dict, dict]:
        """(spec for `jobs.policy_factory`, the settings it depends on) of a method; ManiDP at
        `scale` (0 is DP itself) with the grid's guidance `setting` (the paper's by default)."""
        profile = str(self.profile_path(task))
        if method == "manidp" and scale == 0:
            method = "dp"
        further = self.setting(setting) if method == "manidp" else None
        if further is not None:
            spec = {
                "dir": str(self.train_dir(task, "dp") / "policy"),
                "guidance": "on",
                "profile": str(self.profile_path(task, further.objective)),
                "scale": float(scale),
                **further.guidance(),
            }
            deps = {
                "train": self.train_settings(task, "dp"),
                "profile": self.profile_settings(task, further.objective),
                "scale": float(scale),
                "setting": further.name,
                **further.guidance(),
            }
            return spec, {"method": method, **deps}
        if method == "dp":
            spec = {"dir": str(self.train_dir(task, "dp") / "policy"), "guidance": None, "profile": profile}
            deps = {"train": self.train_settings(task, "dp"), "profile": self.profile_settings(task)}
        elif method == "manidp":
            spec = {
                "dir": str(self.train_dir(task, "dp") / "policy"),
                "guidance": "on",
                "profile": profile,
                "scale": float(scale),
                "variant": self.cfg.guidance_variant,
            }
            deps = {
                "train": self.train_settings(task, "dp"),
                "profile": self.profile_settings(task),
                "scale": float(scale),
                "variant": self.cfg.guidance_variant,
            }
        elif method == "act":
            spec = {"dir": str(self.train_dir(task, "act") / "policy"), "guidance": None, "profile": None}
            deps = {"train": self.train_settings(task, "act")}
        elif method == "gmr":
            spec = {"dir": str(self.train_dir(task, "gmr") / "policy"), "guidance": None, "profile": profile}
            deps = {"gmr": self.train_settings(task, "gmr"), "profile": self.profile_settings(task)}
        else:
            raise InvalidInputError(f"unknown method {method!r}")
        return spec, {"method": method, **deps}

    def eval_settings(self, task: str, deps: dict, seed_base: int, episodes: int, label: str) -> dict:
        return {
            "task": task,
            "policy": deps,
            "label": label,
            "seed_base": seed_base,
            "episodes": episodes,
            "sampling_seed": self.cfg.sampling_seed,
        }

    def tune_settings(self, task: str) -> dict[str, Any]:
        return {
            "train": self.train_settings(task, "dp"),
            "profile": self.profile_settings(task),
            "scales": list(self.cfg.scales),
            "variant": self.cfg.guidance_variant,
            # only with a grid, so that the records made before it stay valid
            **({"grid": self.cfg.to_dict()["guidance_grid"]} if self.cfg.guidance_grid else {}),
            "val_seed": self.cfg.val_seed,
            "val_trials": self.cfg.val_trials,
            "sampling_seed": self.cfg.sampling_seed,
        }


# ------------------------------------------------------------------ evaluations in chunks
def _chunks(seed_base: int, episodes: int, size: int) -> list[tuple[int, int]]:
    return [(seed_base + i, min(size, episodes - i)) for i in range(0, episodes, size)]


def chunk_stages(
    plan: Plan, folder: Path, task: str, deps: dict, seed_base: int, episodes: int, label: str, videos: int
) -> list[tuple[Path, dict]]:
    """(folder, settings) of each chunk of one evaluation (videos of its first `videos` episodes)."""
    out = []
    for start, n in _chunks(seed_base, episodes, plan.cfg.eval_chunk):
        video = max(0, min(n, videos - (start - seed_base)))
        settings = {**plan.eval_settings(task, deps, start, n, label), "video": video}
        out.append((folder / f"seeds_{start}-{start + n - 1}", settings))
    return out


def chunk_jobs(
    plan: Plan,
    folder: Path,
    task: str,
    spec: dict,
    deps: dict,
    seed_base: int,
    episodes: int,
    label: str,
    videos: int,
) -> list[Job]:
    """The unfinished chunk jobs of one evaluation (videos of its first `videos` episodes)."""
    out = []
    for chunk, settings in chunk_stages(plan, folder, task, deps, seed_base, episodes, label, videos):
        if check_stage(chunk, "eval", settings) is None:
            job = Job(
                f"{task}/{label}/{settings['seed_base']}",
                jobs.eval_job,
                {"folder": str(chunk), "spec": spec, "settings": settings},
            )
            job.max_threads = 1  # batch-1 sampling: processes, not threads, make it parallel
            out.append(job)
    return out


def merge_chunks(
    plan: Plan, folder: Path, task: str, deps: dict, seed_base: int, episodes: int, label: str
) -> dict[str, Any]:
    """Merge an evaluation's finished chunks into `folder` (episodes.jsonl by seed, summary.json,
    summary.png); its stage record (result: the summary, the per-seed successes, the chunks' time)."""
    settings = plan.eval_settings(task, deps, seed_base, episodes, label)
    done = check_stage(folder, "evaluation", settings)
    if done is not None and merged_files_ok(folder):
        return done  # else merged again from the chunks: a damaged summary.json is rewritten
    started = start_stage(folder, "evaluation", settings)
    records, seconds = [], 0.0
    for start, n in _chunks(seed_base, episodes, plan.cfg.eval_chunk):
        chunk = folder / f"seeds_{start}-{start + n - 1}"
        record = read_stage(chunk)
        if record is None or not record["done"]:
            raise InvalidInputError(f"{chunk}: the evaluation chunk has not finished")
        seconds += float(record["seconds"])
        records += load_records(chunk)
    seeds = list(range(seed_base, seed_base + episodes))
    by_seed = {r["seed"]: r for r in records}
    summary = summarize(records, task, label, seeds)
    rewrite_lines(folder / "episodes.jsonl", [json.dumps(by_seed[s], allow_nan=False) + "\n" for s in seeds])
    write_json_atomic(folder / "summary.json", summary)
    if plan.cfg.plots:
        plot_summary(
            [by_seed[s] for s in seeds],
            folder / "summary.png",
            title=f"{label} on {task}: MSR {summary['msr']:.2f} over {len(seeds)} episodes",
            difficulty_name=TASKS[task].info.difficulty_name,
        )
    keep = (
        "episodes",
        "successes",
        "msr",
        "tci_mean",
        "tci_std",
        "bme_distance_mean",
        "bme_distance_std",
        "mra",
    )
    result = {
        **{k: summary[k] for k in keep},
        "seeds": seeds,
        "success_per_seed": [bool(by_seed[s]["success"]) for s in seeds],
        "eval_seconds": round(seconds, 3),
    }
    return finish_stage(folder, "evaluation", settings, result, started)


def merged_files_ok(folder: Path) -> bool:
    """Whether a merged evaluation still has its episodes.jsonl and a readable summary.json."""
    try:
        summary = read_json(folder / "summary.json", "evaluation summary")
    except FileFormatError:
        return False
    return isinstance(summary, dict) and (folder / "episodes.jsonl").is_file()


def choose_scale(scales: list[float], successes: list[int]) -> float:
    """The scale with the most validation successes; ties go to the smallest scale (the least
    change from DP), so lambda = 0 is kept unless guidance does better."""
    best = max(successes)
    return min(s for s, k in zip(scales, successes, strict=True) if k == best)


def choose_cell(cells: list[Cell], successes: list[int]) -> Cell:
    """The cell with the most validation successes; ties go to DP (lambda 0), then to the paper's
    guidance, then to the grid's settings in their order, each at its smallest lambda."""
    order = {name: i for i, name in enumerate(dict.fromkeys(n for n, _ in cells))}
    best = max(successes)
    tied = [c for c, k in zip(cells, successes, strict=True) if k == best]
    return min(tied, key=lambda c: (c[1] != 0, order[c[0]] if c[1] != 0 else 0, c[1]))


# ------------------------------------------------------------------ the run
def _run(executor: LocalExecutor | RayExecutor, batch: list[Job], desc: str) -> None:
    if batch:
        executor.run(batch, desc)


def prepare_networks(plan: Plan, executor: LocalExecutor | RayExecutor, nets: tuple[str, ...]) -> None:
    """Demonstrations, profiles and the trained networks / GMM-GMR fits `nets` of every task."""
    from manidp.bench.checks import check_built, check_demos

    cfg = plan.cfg
    demo_workers = max(1, getattr(executor, "workers", 1) // len(cfg.tasks))
    batch = [
        Job(
            f"{t}/demos",
            jobs.demos_job,
            {"folder": str(plan.demos_dir(t)), "settings": plan.demos_settings(t), "workers": demo_workers},
            max_threads=1,  # the simulation is single-threaded; its worker processes share the cores
        )
        for t in cfg.tasks
        if check_stage(plan.demos_dir(t), "demos", plan.demos_settings(t)) is None
    ]
    _run(executor, batch, "demonstrations")
    for t in cfg.tasks:  # the demonstrations as recorded now: what was built from others is refused
        check_built(plan, t, nets, check_demos(plan, t))
    batch = []
    for t in cfg.tasks:
        demos = str(plan.demos_dir(t))
        for objective in plan.objectives():
            settings = plan.profile_settings(t, objective)
            if check_stage(plan.profile_dir(t, objective), "profile", settings) is None:
                batch.append(
                    Job(
                        f"{t}/profile" if objective == "bme" else f"{t}/profile_{objective}",
                        jobs.profile_job,
                        {
                            "folder": str(plan.profile_dir(t, objective)),
                            "demos_dir": demos,
                            "settings": settings,
                        },
                    )
                )
        for net in nets:
            folder, settings = plan.train_dir(t, net), plan.train_settings(t, net)
            stage = "gmr" if net == "gmr" else "train"
            if check_stage(folder, stage, settings) is not None:
                continue
            fn = jobs.gmr_job if net == "gmr" else jobs.train_job
            gpus = 1.0 if net != "gmr" and cfg.device == "cuda" else 0.0
            batch.append(
                Job(
                    f"{t}/train/{net}",
                    fn,
                    {"folder": str(folder), "demos_dir": demos, "settings": settings},
                    gpus,
                )
            )
    # longest first, so that the short fits fill the cores while the networks train
    order = {"dp": 0, "act": 1, "profile": 2, "profile_torque_bme": 2, "gmr": 3}
    batch.sort(key=lambda j: order.get(j.key.rsplit("/", 1)[-1], 9))
    _run(executor, batch, "profiles and training")


def tune(
    plan: Plan,
    executor: LocalExecutor | RayExecutor,
    tasks: tuple[str, ...],
    cells: list[Cell],
    extra: list[Job] | None = None,
) -> dict[str, dict[Cell, Any]]:
    """ManiDP on the validation seeds at every cell (guidance setting, lambda) of every task (with
    `extra` jobs run in the same batch); {task: {cell: merged evaluation record}}."""
    cfg = plan.cfg
    batch = list(extra or [])
    for t in tasks:
        for c in cells:
            spec, deps = plan.policy(t, "manidp", c[1], c[0])
            batch += chunk_jobs(
                plan, plan.cell_dir(t, c), t, spec, deps, cfg.val_seed, cfg.val_trials, cell_label(c), 0
            )
    _run(executor, batch, "validation and test episodes")
    out: dict[str, dict[Cell, Any]] = {}
    for t in tasks:
        out[t] = {}
        for c in cells:
            _, deps = plan.policy(t, "manidp", c[1], c[0])
            out[t][c] = merge_chunks(
                plan, plan.cell_dir(t, c), t, deps, cfg.val_seed, cfg.val_trials, cell_label(c)
            )
    return out


def _tuning_record(plan: Plan, task: str, per_cell: dict[Cell, dict[str, Any]]) -> dict[str, Any]:
    """The tuning stage's record: the paper's scales and successes (`scales`, `val_successes`, as
    before the grid), every cell of the grid (`grid`) and the chosen one (`chosen`: lambda,
    `chosen_setting`: its guidance setting)."""
    settings = plan.tune_settings(task)
    done = check_stage(plan.tune_dir(task), "tuning", settings)
    if done is not None:
        return done
    started = start_stage(plan.tune_dir(task), "tuning", settings)
    cells = tune_cells(plan.cfg)
    res = {c: per_cell[c]["result"] for c in cells}
    paper = [c for c in cells if c[0] == PAPER]
    successes = [int(res[c]["successes"]) for c in cells]
    setting, scale = choose_cell(cells, successes)
    result = {
        "scales": [c[1] for c in paper],
        "val_successes": [int(res[c]["successes"]) for c in paper],
        "val_trials": plan.cfg.val_trials,
        "val_seeds": [plan.cfg.val_seed, plan.cfg.val_seed + plan.cfg.val_trials - 1],
        "val_tci": [res[c]["tci_mean"] for c in paper],
        "val_bme_distance": [res[c]["bme_distance_mean"] for c in paper],
        "grid": [
            {
                "setting": c[0],
                **({} if plan.setting(c[0]) is None else plan.setting(c[0]).guidance()),
                "scale": c[1],
                "successes": int(res[c]["successes"]),
                "tci": res[c]["tci_mean"],
                "bme_distance": res[c]["bme_distance_mean"],
            }
            for c in cells
        ],
        "chosen": scale,
        "chosen_setting": setting,
        "rule": "most validation successes; ties to DP (lambda 0), then the paper's guidance, then the "
        "grid's settings in order, each at its smallest lambda",
    }
    return finish_stage(plan.tune_dir(task), "tuning", settings, result, started)


def run_bench(
    cfg: BenchConfig, out: str | Path, executor: LocalExecutor | RayExecutor | None = None
) -> dict[str, Any]:
    """Run (or resume) the benchmark into `out`; the results (also OUT/results.json and .csv)."""
    from manidp.bench.checks import check_run
    from manidp.bench.earlier import finished_evaluations, reported_config
    from manidp.bench.results import build_results, write_results

    cfg.check()
    out = prepare_output_dir(out)
    plan = Plan(cfg, out)
    nets = (*cfg.learned, *(("gmr",) if "gmr" in cfg.methods else ()))
    check_run(plan, nets)  # before any work: other settings, or inputs that changed, are refused
    reported = reported_config(cfg, out / CONFIG_FILE)  # with an earlier run's methods
    executor = executor or make_executor(cfg.workers, cfg.ray, cfg.threads)
    prepare_networks(plan, executor, nets)

    # DP / ACT / GMM-GMR on the test seeds, beside ManiDP's validation episodes
    fixed = [m for m in cfg.methods if m != "manidp"]
    test_jobs = []
    for t in cfg.tasks:
        for m in fixed:
            spec, deps = plan.policy(t, m)
            test_jobs += chunk_jobs(
                plan, plan.eval_dir(t, m), t, spec, deps, cfg.test_seed, cfg.trials, m, cfg.videos
            )
    tuned: dict[str, dict[str, Any]] = {}
    if "manidp" in cfg.methods:
        per_task = tune(plan, executor, cfg.tasks, tune_cells(cfg), extra=test_jobs)
        tuned = {t: _tuning_record(plan, t, per_task[t]) for t in cfg.tasks}
        batch = []
        for t in cfg.tasks:
            setting, scale = chosen_cell(tuned[t]["result"])
            spec, deps = plan.policy(t, "manidp", scale, setting)
            batch += chunk_jobs(
                plan,
                plan.eval_dir(t, "manidp"),
                t,
                spec,
                deps,
                cfg.test_seed,
                cfg.trials,
                "manidp",
                cfg.videos,
            )
        _run(executor, batch, "ManiDP test episodes")
    else:
        _run(executor, test_jobs, "test episodes")
    evals: dict[str, dict[str, dict[str, Any]]] = {}
    for t in cfg.tasks:
        evals[t] = {}
        for m in cfg.methods:
            setting, scale = chosen_cell(tuned[t]["result"]) if m == "manidp" else (PAPER, None)
            _, deps = plan.policy(t, m, scale, setting)
            evals[t][m] = merge_chunks(plan, plan.eval_dir(t, m), t, deps, cfg.test_seed, cfg.trials, m)
    earlier = [m for m in reported.methods if m not in cfg.methods]
    found = finished_evaluations(plan, earlier, evals, tuned)
    reported = reported.with_changes(
        methods=tuple(m for m in reported.methods if m in (*cfg.methods, *found))
    )
    results = build_results(Plan(reported, out), evals, tuned)
    write_json_atomic(out / CONFIG_FILE, reported.to_dict())
    write_results(results, out)
    return results
