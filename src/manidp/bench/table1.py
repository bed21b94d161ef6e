"""Table I of the paper for one task: how well SPD-GMR and flat GMM-GMR reproduce the expert BMEs.

The expert demonstrations are the `n_demos` episodes of a folder with the highest mean TCI (as the
paper: five demonstrations); their BMEs (BAM or BRM, 3x3 translational blocks) at t = step / fps
seconds are the data. Each method is scored twice with MRA = exp(-mean_t d^2(demo_t, reproduction_t)),
d the affine-invariant distance:

- in sample: fitted on all demonstrations, each demonstration scored against the profile;
- leave one demonstration out: for each demonstration, fitted on the others and scored on it.

Flat GMM-GMR outputs outside the SPD cone are projected onto it before scoring and counted
(`manidp.eval.profile_metrics`). The result is a JSON-serialisable dict (see `table1_for_task`),
with the curves that the report's Fig. 4 / Fig. 5 pictures are drawn from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from manidp.data.expert_profile import load_profile_demos
from manidp.errors import InvalidInputError
from manidp.eval.profile_metrics import NON_SPD_REL_FLOOR, ReproductionScore, score_profiles
from manidp.eval.profile_report import METHODS, fit_and_regress

KINDS = ("bam", "brm")
CURVE_DIGITS = 8
"""Significant digits of the matrices stored for the pictures (not used for any score)."""
MRA_DEFINITION = (
    "MRA = exp(-mean over steps of d^2(demonstrated BME, reproduced BME)), d the affine-invariant "
    "distance; mean ± std (ddof 0) over the demonstrations"
)


def _rounded(x: Any) -> Any:
    """Nested lists of floats with CURVE_DIGITS significant digits (compact JSON)."""
    a = np.asarray(x.detach().cpu() if hasattr(x, "detach") else x, dtype=np.float64)
    return np.vectorize(lambda v: float(f"{v:.{CURVE_DIGITS}g}"), otypes=[float])(a).tolist()


def _score_dict(score: ReproductionScore, seconds: float) -> dict[str, Any]:
    return {
        **score.to_dict(),
        "non_spd_share": score.non_spd_steps / score.n_steps,
        "fit_regress_seconds": round(seconds, 4),
    }


def table1_for_task(
    demos_dir: str | Path,
    kind: str,
    n_components: int = 5,
    n_demos: int = 5,
    seed: int = 0,
    *,
    robot: str | None = "aloha",
    select: str | None = None,
    curves: bool = True,
) -> dict[str, Any]:
    """MRA of SPD-GMR and Euclidean GMM-GMR on the expert BMEs of one task's demonstrations.

    demos_dir: a folder of episode files (native HDF5 with /observations/qpos and /observations/tci).
    kind: "bam" (symmetric tasks) or "brm" (asymmetric). robot: the BMEs are computed from qpos with
    this robot (`DualArm.named`); None reads the files' /observations/bme instead.
    select: another selection rule of `load_profile_demos` ("first:K", "all"); default
    "best-tci:<n_demos>", the paper's five most task-compatible demonstrations.
    seed: torch's seed while fitting; both fits are deterministic (K equal time bins initialise EM),
    so it only matters if an initialisation ever draws random numbers. It is recorded.

    Returns {"kind", "demos_dir", "robot", "select", "episodes", "episode_steps", "mean_tci",
    "demo_condition_number_max", "n_components", "n_demos", "seed", "mra_definition",
    "non_spd_rel_floor", "methods": {"SPD-GMR" | "GMM-GMR": {"in_sample": score, "leave_one_out":
    score}}, "curves": {...} or None}, each score with
    mra_mean, mra_std, mra_per_demo, non_spd_steps, n_steps, non_spd_share, mra_on_spd_steps,
    fit_regress_seconds. `curves` holds the demonstrations' BMEs, both in-sample profiles on the
    longest demonstration's times and the SPD-GMM centres, for the pictures."""
    if kind not in KINDS:
        raise InvalidInputError(f"kind must be one of {KINDS}, got {kind!r}")
    if int(n_demos) < 2:
        raise InvalidInputError(f"n_demos must be at least 2 (leave-one-out needs two), got {n_demos}")
    select = select or f"best-tci:{int(n_demos)}"
    demos = load_profile_demos(demos_dir, robot=robot, kind=kind, select=select)
    if len(demos.files) < 2:
        raise InvalidInputError(
            f"{demos_dir} holds {len(demos.files)} episode(s); Table I needs at least 2 demonstrations"
        )
    torch.manual_seed(seed)
    t_all, x_all = demos.flat()
    methods: dict[str, Any] = {}
    profiles: dict[str, Any] = {}
    longest = int(np.argmax([len(t) for t in demos.t]))
    for name, (_, cls) in METHODS.items():
        model, reps, seconds = fit_and_regress(cls, n_components, t_all, x_all, [*demos.t, demos.t[longest]])
        in_sample = _score_dict(score_profiles(demos.bme, reps[:-1]), seconds)
        held_out, loo_seconds = [], 0.0
        for j in range(len(demos.files)):
            rest = [i for i in range(len(demos.files)) if i != j]
            t_fit = np.concatenate([demos.t[i] for i in rest])
            x_fit = np.concatenate([demos.bme[i] for i in rest])
            _, (rep,), s = fit_and_regress(cls, n_components, t_fit, x_fit, [demos.t[j]])
            held_out.append(rep)
            loo_seconds += s
        loo = _score_dict(score_profiles(demos.bme, held_out), loo_seconds)
        methods[name] = {"in_sample": in_sample, "leave_one_out": loo}
        profiles[name] = (model, reps[-1])
    eig = np.linalg.eigvalsh(x_all)
    result: dict[str, Any] = {
        "kind": kind,
        "demos_dir": str(demos_dir),
        "robot": robot,
        "select": select,
        "episodes": [f.name for f in demos.files],
        "episode_steps": [len(t) for t in demos.t],
        "mean_tci": demos.mean_tci,
        "demo_condition_number_max": float((eig[:, -1] / eig[:, 0]).max()),
        "n_components": int(n_components),
        "n_demos": len(demos.files),
        "seed": int(seed),
        "mra_definition": MRA_DEFINITION,
        "non_spd_rel_floor": NON_SPD_REL_FLOOR,
        "methods": methods,
        "curves": None,
    }
    if curves:
        spd_model = profiles["SPD-GMR"][0]
        result["curves"] = {
            "t": _rounded(demos.t[longest]),
            "demos": [
                {"episode": f.name, "t": _rounded(t), "bme": _rounded(x)}
                for f, t, x in zip(demos.files, demos.t, demos.bme, strict=True)
            ],
            "profiles": {name: _rounded(rep) for name, (_, rep) in profiles.items()},
            "centres": {"t": _rounded(spd_model.time_means_), "bme": _rounded(spd_model.spd_means_)},
        }
    return result
