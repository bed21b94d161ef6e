"""The benchmark's jobs: module-level functions of JSON-able arguments, so that a process pool or
Ray can run them anywhere the output folder is reachable.

Each job owns one stage folder (see `manidp.bench.stage`): it returns at once with the stored
record when the stage has finished with the same settings, refuses other settings, and otherwise
runs (resuming what a killed run left: demos, training and evaluation resume on their own) and
records its result. Every job returns its stage record.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any

from manidp.bench.stage import check_stage, finish_stage, start_stage
from manidp.errors import InvalidInputError
from manidp.utils.io import files_fingerprint, prepare_output_dir, read_jsonl, write_json_atomic

ROBOT = "aloha"


def demos_inputs(folder: str | Path) -> dict[str, Any]:
    """What a demonstrations folder holds now: its episode files' names and their fingerprint
    (SHA-256 over names and contents), recorded by the demos stage and by every stage that reads
    them, so a rerun notices a file deleted, replaced or added since."""
    from manidp.data.dataset import episode_files

    folder = Path(folder)
    files = episode_files(folder) if folder.is_dir() and any(folder.glob("*.hdf5")) else []
    return {"files": [f.name for f in files], "fingerprint": files_fingerprint(files)}


def _begin(folder: str | Path, stage: str, settings: dict[str, Any]) -> tuple[dict | None, float]:
    prepare_output_dir(folder)
    done = check_stage(folder, stage, settings)
    return done, (0.0 if done is not None else start_stage(folder, stage, settings))


def demos_job(folder: str, settings: dict[str, Any], workers: int = 1) -> dict[str, Any]:
    """Record `settings["n"]` successful scripted demonstrations of `settings["task"]`."""
    from manidp.sim.demos import DemoConfig, generate_demos

    done, started = _begin(folder, "demos", settings)
    if done is not None:
        return done
    cfg = DemoConfig(
        task=settings["task"],
        n=settings["n"],
        out=Path(folder),
        workers=workers,
        base_seed=settings["base_seed"],
        posture=settings["posture"],
        length=settings.get("length", "done"),  # stages recorded before `length` existed
    )
    summary = generate_demos(cfg)
    if summary["episodes"] < cfg.n:
        raise InvalidInputError(
            f"{folder}: only {summary['episodes']} of {cfg.n} demonstrations of {cfg.task} succeeded within "
            f"{cfg.n * cfg.max_tries_per_demo} tries; rerun to try further seeds"
        )
    result = {"episodes": summary["episodes"], **demos_inputs(folder)}
    return finish_stage(folder, "demos", settings, result, started)


def profile_job(folder: str, demos_dir: str, settings: dict[str, Any]) -> dict[str, Any]:
    """The expert SPD-GMR profile (`profile.json`) from the demonstrations chosen by
    `settings["select"]` (the paper's five with the highest TCI), and its reproduction MRA."""
    from manidp.data.expert_profile import fit_profile_from_episodes

    done, started = _begin(folder, "profile", settings)
    if done is not None:
        return done
    inputs = demos_inputs(demos_dir)["fingerprint"]
    model, _, summary = fit_profile_from_episodes(
        demos_dir,
        ROBOT,
        settings["kind"],
        settings["select"],
        n_components=settings["components"],
        source=settings.get("source"),
        shift=settings.get("shift"),
        objective=settings.get("objective", "bme"),
    )
    model.save(Path(folder) / "profile.json")
    write_json_atomic(Path(folder) / "fit_summary.json", summary)
    result = {k: summary[k] for k in ("episodes", "mra_mean", "mra_std", "em_iterations", "converged")}
    result["demos_fingerprint"] = inputs
    return finish_stage(folder, "profile", settings, result, started)


def _accelerator(device: str):
    import torch
    from accelerate import Accelerator

    if device == "cuda" and not torch.cuda.is_available():
        raise InvalidInputError("device 'cuda' was asked for, but torch sees no CUDA device here")
    return Accelerator(cpu=device == "cpu")


def _overrides(raw: dict[str, Any]) -> dict[str, Any]:
    """Policy overrides read back from JSON: lists (e.g. down_dims) as the tuples configs hold."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()}


def train_job(folder: str, demos_dir: str, settings: dict[str, Any]) -> dict[str, Any]:
    """Train DP or ACT (`settings["policy"]`) on the demonstrations into `folder` (checkpoint/,
    policy/, metrics.jsonl); a killed run resumes from its last checkpoint."""
    from manidp.train import TrainConfig, train
    from manidp.train.checkpoint import METRICS_FILE, find_checkpoint, leftovers

    done, started = _begin(folder, "train", settings)
    if done is not None:
        return done
    overrides = _overrides(settings["policy_overrides"])
    if settings["policy"] == "act":
        # ACT's own optimiser preset (lr 1e-5) would otherwise replace the bench's lr, as
        # `manidp train --lr` also overrides it
        overrides.setdefault("optimizer_lr", settings["lr"])
    cfg = TrainConfig(
        policy=settings["policy"],
        data=Path(demos_dir),
        out=Path(folder),
        preset=settings["preset"],
        steps=settings["steps"],
        batch_size=settings["batch_size"],
        lr=settings["lr"],
        warmup_steps=settings["warmup_steps"],
        checkpoint_every=settings["checkpoint_every"],
        seed=settings["seed"],
        kind=settings["kind"],
        policy_overrides=overrides,
    )
    inputs = demos_inputs(demos_dir)["fingerprint"]
    ckpt = Path(folder) / "checkpoint"
    resume = find_checkpoint(ckpt) is not None
    # a run killed before its first checkpoint left nothing to resume: start it again there
    train(
        cfg,
        resume=resume,
        overwrite=not resume and bool(leftovers(ckpt)),
        accelerator=_accelerator(settings["device"]),
    )
    rows = read_jsonl(Path(folder) / METRICS_FILE, "training metrics")
    last = rows[-1] if rows else {}
    result = {"steps": cfg.steps, "final_loss": last.get("loss"), "final_val_loss": last.get("val_loss")}
    result["demos_fingerprint"] = inputs
    return finish_stage(folder, "train", settings, result, started)


def gmr_job(folder: str, demos_dir: str, settings: dict[str, Any]) -> dict[str, Any]:
    """Fit the GMM-GMR baseline (K = settings["components"]) into `folder`/policy."""
    from manidp.policies.gmr import fit_gmr_policy

    done, started = _begin(folder, "gmr", settings)
    if done is not None:
        return done
    inputs = demos_inputs(demos_dir)["fingerprint"]
    policy = fit_gmr_policy(demos_dir, settings["components"], out=folder)
    result = {"n_components": policy.gmm.n_components, "demos_fingerprint": inputs}
    return finish_stage(folder, "gmr", settings, result, started)


def policy_factory(spec: dict[str, Any]):
    """A picklable factory of the policy `spec` names: {"dir", "guidance" (None | "on" | "off"),
    "profile" (a path or None), "scale", "variant", "window" and "objective" (with guidance "on")}."""
    from manidp.policies.loading import load_policy

    changes = {k: spec[k] for k in ("scale", "variant", "window", "objective") if spec.get(k) is not None}
    return partial(
        load_policy, spec["dir"], guidance=spec.get("guidance"), profile=spec.get("profile"), **changes
    )


def eval_job(folder: str, spec: dict[str, Any], settings: dict[str, Any]) -> dict[str, Any]:
    """Evaluate the policy of `spec` on `settings["task"]`, episodes seeded settings["seed_base"],
    ... (`manidp.eval.evaluate_policy` in this process: episodes.jsonl, summary.json, videos)."""
    from manidp.eval.policy_eval import EvalConfig, evaluate_policy, policy_source

    done, started = _begin(folder, "eval", settings)
    if done is not None:
        return done
    factory = policy_factory(spec)
    cfg = EvalConfig(
        task=settings["task"],
        episodes=settings["episodes"],
        out=Path(folder),
        seed_base=settings["seed_base"],
        workers=1,
        video=settings["video"],
        sampling_seed=settings["sampling_seed"],
        plot=False,
        label=settings["label"],
        policy_source=policy_source(spec["dir"], spec.get("profile"), spec.get("guidance")),
    )
    summary = evaluate_policy(factory, cfg, progress=False)
    result = {k: summary[k] for k in ("episodes", "successes", "msr", "tci_mean")}
    return finish_stage(folder, "eval", settings, result, started)
