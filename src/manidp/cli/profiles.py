"""`synth-bme`, `fit-bme` and `demo --profiles`: manipulability profiles of demonstrations."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from manidp.cli.args import (
    ROBOTS,
    nonnegative_float,
    nonnegative_int,
    positive_int,
)
from manidp.errors import ManidpError


def _cmd_synth_bme(args: argparse.Namespace) -> int:
    from manidp.data import SyntheticBMEConfig, save_bme_npz, synthesize_bme_demos

    cfg = SyntheticBMEConfig(scenario=args.scenario, n_demos=args.demos, n_steps=args.steps, seed=args.seed)
    demos = synthesize_bme_demos(cfg)
    path = save_bme_npz(args.out, demos)
    print(f"wrote {demos.n_demos} demonstrations x {demos.t.shape[1]} steps of {cfg.scenario!r} to {path}")
    return 0


def _cmd_fit_bme(args: argparse.Namespace) -> int:
    import numpy as np

    from manidp.data import load_bme_npz
    from manidp.eval.profile_metrics import score_reproduction
    from manidp.learning import SPDGMM, EuclideanGMM

    if args.data is not None:
        return _fit_bme_from_episodes(args)
    demos = load_bme_npz(args.npz)
    cls = SPDGMM if args.method == "spd" else EuclideanGMM
    t_all, x_all = demos.flat()
    model = cls(args.components, reg=args.reg).fit(t_all, x_all)
    model.save(args.out)
    times, inverse = np.unique(demos.t.reshape(-1), return_inverse=True)
    means, _ = model.regress(times)
    score = score_reproduction(demos.X, means[inverse].reshape(demos.X.shape))
    summary = {
        "model": str(args.out),
        "method": args.method,
        "n_components": args.components,
        "n_samples": int(t_all.shape[0]),
        "em_iterations": model.n_iter_,
        "converged": model.converged_,
        **score.to_dict(),
    }
    if args.plot:
        from manidp.viz import plot_eigenvalue_profiles

        grid = np.linspace(times.min(), times.max(), 200)
        plot_eigenvalue_profiles(
            demos.t,
            demos.X,
            grid,
            {"SPD-GMR" if args.method == "spd" else "GMM-GMR": model.regress(grid)[0]},
            args.plot,
            title=f"profile fitted to {args.npz}",
        )
        summary["plot"] = str(args.plot)
    print(json.dumps(summary, indent=2))
    return 0


def _fit_bme_from_episodes(args: argparse.Namespace) -> int:
    from manidp.data.expert_profile import fit_profile_from_episodes

    if args.method != "spd":
        raise ManidpError("--data fits the SPD-GMR expert profile; --method euclidean needs --npz")
    model, demos, summary = fit_profile_from_episodes(
        args.data, args.robot, args.kind, args.select, args.episodes, args.components, args.reg,
        args.source, args.shift, args.format, args.objective,
    )  # fmt: skip
    model.save(args.out)
    if args.select is None and not args.episodes:
        print(summary["selection"], file=sys.stderr)  # which default applied (no TCI: all episodes)
    summary = {"model": str(args.out), **summary}
    if args.plot:
        from manidp.viz import plot_eigenvalue_profiles

        t_pad, x_pad = demos.padded()
        grid = np.linspace(0.0, float(t_pad.max()), 200)
        plot_eigenvalue_profiles(
            t_pad,
            x_pad,
            grid,
            {"SPD-GMR": model.regress(grid)[0]},
            args.plot,
            title=f"{args.kind.upper()} profile from {len(demos.files)} episodes of {args.data}",
        )
        summary["plot"] = str(args.plot)
    print(json.dumps(summary, indent=2))
    return 0


def run_profile_demo(out: Path, demos: int, components: int, seed: int, plots: bool) -> int:
    """`manidp demo --profiles`: the synthetic profile-learning benchmark (Table I's method on
    synthetic BMEs: SPD-GMR against flat GMM-GMR)."""
    from manidp.eval import ProfileBenchmarkConfig, run_profile_benchmark

    cfg = ProfileBenchmarkConfig(
        out=Path(out), n_demos=demos, n_components=components, seed=seed, plots=plots
    )
    results = run_profile_benchmark(cfg)
    print(f"\nMRA (mean ± std over {cfg.n_demos} demonstrations), K = {cfg.n_components}:")
    for scenario, per in results["scenarios"].items():
        for method, r in per["methods"].items():
            print(
                f"  {scenario:8s} {method:8s} {r['mra_mean']:.4f} ± {r['mra_std']:.4f}"
                f"   non-SPD steps {r['non_spd_steps']}/{r['n_steps']}"
            )
    print(f"wrote {cfg.out}/results.json, results.csv, report.md and pictures")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this group's commands to the `manidp` parser."""
    p = sub.add_parser(
        "synth-bme",
        help="write synthetic bimanual manipulability demonstrations (.npz)",
        description="Synthesise demonstrations of a two-arm spatial robot's translational BAM.",
    )
    p.add_argument(
        "--scenario",
        default="turning",
        choices=["turning", "gentle"],
        help="turning: elongated, rotating ellipsoids; gentle: round, slowly changing (default turning)",
    )
    p.add_argument("--demos", type=positive_int, default=5, help="number of demonstrations (default 5)")
    p.add_argument(
        "--steps", type=positive_int, default=100, help="steps per demonstration at 10 Hz (default 100)"
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    p.add_argument("--out", type=Path, required=True, help="output .npz file")
    p.set_defaults(func=_cmd_synth_bme)

    p = sub.add_parser(
        "fit-bme",
        help="fit a manipulability profile (SPD-GMM/GMR) to demonstrations",
        description="Fit a time-driven GMM to (t, X) demonstrations and report the MRA of its "
        "reproduction. Input: an .npz with 't' (N,) or (D, T) and 'X' (..., d, d), or a folder of "
        "episodes (--data) whose BMEs over time (t = step / fps) are the demonstrations.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--npz", type=Path, help="demonstrations (.npz with keys t and X)")
    src.add_argument(
        "--data", type=Path, help="the expert demonstrations: a folder of HDF5 episodes or a LeRobot dataset"
    )
    p.add_argument(
        "--format", choices=["hdf5", "lerobot"], default=None, help="format of --data (default: detected)"
    )
    p.add_argument(
        "--source",
        choices=["actions", "qpos"],
        default=None,
        help="with --data: the BMEs of the commanded /action (what the guidance evaluates) or of the "
        "measured qpos (default: actions with --robot, else the files' stored qpos BMEs)",
    )
    p.add_argument(
        "--shift",
        type=nonnegative_int,
        default=None,
        help="with --data: the BME of step i + N at time i (N = 1: the posture action i leads to)",
    )
    p.add_argument(
        "--robot",
        default=None,
        choices=ROBOTS,
        help="with --data: compute BMEs from qpos for this robot (e.g. aloha)",
    )
    p.add_argument(
        "--kind", default="bam", choices=["bam", "brm"], help="with --data: BAM or BRM (default bam)"
    )
    p.add_argument(
        "--select",
        default=None,
        help="with --data: best-tci:K, first:K or all (default: best-tci:5, the paper's five most "
        "task-compatible, when every episode carries /observations/tci as simulated demonstrations do; "
        "all episodes when none does, as real ALOHA / X-Trainer / LeRobot recordings: TCI needs the "
        "task's directions and demands, which the data does not name)",
    )
    p.add_argument("--episodes", nargs="+", default=None, help="with --data: these episode files instead")
    p.add_argument(
        "--objective",
        default="bme",
        choices=["bme", "torque_bme"],
        help="with --data and --robot: the ellipsoid to profile: bme (default) or torque_bme, the "
        "torque-aware one that ManiDP's guidance with objective torque_bme compares",
    )
    p.add_argument(
        "--method",
        default="spd",
        choices=["spd", "euclidean"],
        help="spd: Riemannian SPD-GMM (default); euclidean: flat GMM-GMR baseline",
    )
    p.add_argument(
        "--components", type=positive_int, default=5, help="number of Gaussian components (default 5)"
    )
    p.add_argument(
        "--reg",
        type=nonnegative_float,
        default=1e-4,
        help="relative covariance regularisation (default 1e-4)",
    )
    p.add_argument("--out", type=Path, required=True, help="output model file (.json)")
    p.add_argument("--plot", type=Path, default=None, help="also write a PNG of the eigenvalue profiles")
    p.set_defaults(func=_cmd_fit_bme)
