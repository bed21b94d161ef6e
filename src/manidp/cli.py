"""The `manidp` command. Each sub-command maps its flags onto the library's typed configs."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from manidp import __version__
from manidp.errors import FileFormatError, InvalidInputError, ManidpError

ROBOTS = ("aloha", "nova2_xtrainer")


# ------------------------------------------------------------------ argument types (checked at parse time)
def _int(text: str, low: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    return _int(text, 1, "a positive integer")


def nonnegative_int(text: str) -> int:
    """An integer >= 0."""
    return _int(text, 0, "an integer >= 0")


def _float(text: str, ok: Callable[[float], bool], what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(value) or not ok(value):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    return _float(text, lambda v: v > 0, "a finite number > 0")


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    return _float(text, lambda v: v >= 0, "a finite number >= 0")


def positive_int_list(text: str) -> tuple[int, ...]:
    """'32,64' -> (32, 64): comma-separated positive integers."""
    parts = text.split(",")
    try:
        values = tuple(int(v) for v in parts)
    except ValueError:
        values = ()
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(
            f"expected comma-separated positive integers (e.g. 32,64), got {text!r}"
        )
    return values


def _at_least_two(text: str) -> int:
    return _int(text, 2, "an integer >= 2")


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (the command, the problem, where to read more), exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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
    from manidp.data.expert_profile import fit_expert_profile, load_profile_demos, reproduction_mra

    if args.method != "spd":
        raise ManidpError("--data fits the SPD-GMR expert profile; --method euclidean needs --npz")
    demos = load_profile_demos(args.data, args.robot, args.kind, args.select, args.episodes)
    model = fit_expert_profile(demos, args.components, args.reg)
    model.save(args.out)
    per_demo = reproduction_mra(model, demos)
    summary = {
        "model": str(args.out),
        "kind": args.kind,
        "robot": args.robot,
        "episodes": [f.name for f in demos.files],
        "mean_tci": demos.mean_tci,
        "n_samples": int(sum(len(t) for t in demos.t)),
        "em_iterations": model.n_iter_,
        "converged": model.converged_,
        "mra_mean": float(np.mean(per_demo)),
        "mra_std": float(np.std(per_demo)),
        "mra_per_demo": per_demo,
    }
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


def _cmd_demo(args: argparse.Namespace) -> int:
    from manidp.eval import ProfileBenchmarkConfig, run_profile_benchmark

    cfg = ProfileBenchmarkConfig(
        out=Path(args.out),
        n_demos=args.demos,
        n_components=args.components,
        seed=args.seed,
        plots=not args.no_plots,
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


def _parse_direction(text: str) -> tuple[list[float], str]:
    """'1,0,0:force' -> ([1, 0, 0], 'force'): three finite numbers, not all zero."""
    vec, _, kind = text.partition(":")
    kind = kind or "velocity"
    expected = f"expected X,Y,Z[:velocity|force] (finite, not all zero), got {text!r}"
    try:
        values = [float(v) for v in vec.split(",")]
    except ValueError as err:
        raise argparse.ArgumentTypeError(expected) from err
    if len(values) != 3 or kind not in ("velocity", "force"):
        raise argparse.ArgumentTypeError(expected)
    if not all(math.isfinite(v) for v in values) or not any(values):
        raise argparse.ArgumentTypeError(expected)
    return values, kind


def _cmd_synth_episode(args: argparse.Namespace) -> int:
    from manidp.data import synthetic_joint_trajectory, write_episode
    from manidp.eval.episode_analysis import load_robot

    arm = load_robot(args.robot)
    qpos = synthetic_joint_trajectory(arm.home.numpy(), steps=args.steps, seed=args.seed)
    write_episode(
        args.out, qpos, fps=10.0, attrs={"robot": args.robot, "source": "synthetic", "seed": args.seed}
    )
    print(f"wrote a synthetic {args.robot} episode of {args.steps} steps at 10 Hz to {args.out}")
    return 0


def _cmd_analyze(args: argparse.Namespace) -> int:
    from manidp.eval.episode_analysis import AnalysisConfig, analyze_episode

    cfg = AnalysisConfig(robot=args.robot, kind=args.kind)
    if args.direction:
        cfg.directions = [d for d, _ in args.direction]
        cfg.kinds = [k for _, k in args.direction]
    summary = analyze_episode(args.episode, args.out, cfg)
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.out}/bme.csv, analysis.json, ellipsoids.png, eigenvalues.png")
    return 0


def _cmd_demos(args: argparse.Namespace) -> int:
    from manidp.sim.demos import DemoConfig, generate_demos

    cfg = DemoConfig(
        posture=args.posture,
        task=args.task,
        n=args.n,
        out=args.out,
        workers=args.workers,
        cameras=tuple(args.cameras),
        base_seed=args.seed,
    )
    start = time.perf_counter()
    summary = generate_demos(cfg)
    summary["seconds"] = round(time.perf_counter() - start, 1)
    print(json.dumps(summary, indent=2))
    return 0 if summary["episodes"] >= args.n else 1


def _cmd_validate_task(args: argparse.Namespace) -> int:
    from manidp.sim.validate import ValidationConfig, validate_task
    from manidp.utils.io import write_json_atomic

    cfg = ValidationConfig(
        task=args.task,
        episodes=args.episodes,
        replays=args.replays,
        mechanism=args.mechanism,
        sweep_seeds=args.sweep_seeds,
        workers=args.workers,
    )
    start = time.perf_counter()
    result = validate_task(cfg, progress=not args.json)
    result["seconds"] = round(time.perf_counter() - start, 1)
    if args.video:
        _validation_videos(args.task, args.video)
        result["videos"] = str(args.video)
    if args.out is not None:
        if "posture_sweep" in result:
            from manidp.viz.sweep import plot_posture_sweep

            picture = args.out.with_name(f"{args.out.stem}_posture_sweep.png")
            args.out.parent.mkdir(parents=True, exist_ok=True)
            result["posture_sweep"]["picture"] = str(
                plot_posture_sweep(result["posture_sweep"], picture, args.task)
            )
        write_json_atomic(args.out, result)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{args.task}: success over {args.episodes} seeded episodes ({result['seconds']} s)")
    for key in ("compatible", "incompatible", "idle", "random_walk"):
        print(f"  {key:12s} {result[key]:.2f}   mean TCI {result['tci'][key]:.3f}")
    print(
        f"  replay       {result['replay']:.2f}   (recorded {result['replay_recorded']:.2f}, "
        f"agreement {result['replay_agreement']:.2f})"
    )
    if "posture_sweep" in result:
        sweep, rescue, demand = result["posture_sweep"], result["capacity_rescue"], result["demand"]
        print(f"  posture sweep ({sweep['seeds']} seeds per bin): s, success, mean TCI")
        for s, rate, tci in zip(sweep["postures"], sweep["success"], sweep["tci"], strict=True):
            print(f"    {s:.1f}  {rate:.2f}  {tci:.3f}")
        print(
            f"  capacity rescue ({rescue['limit']} limit x{rescue['scale']:g}): incompatible expert "
            f"{rescue['success']:.2f}"
        )
        key = demand["limit"]
        print(
            f"  demand: {demand['kinds']} {demand['demands']}; "
            f"peak {key} / limit per joint (mean over episodes)"
        )
        for expert in ("compatible", "incompatible"):
            fractions = " ".join(f"{f:.2f}" for f in demand[expert][f"peak_{key}_fraction_of_limit"])
            print(f"    {expert:12s} {fractions}  at the limit: {demand[expert][f'{key}_saturated_joints']}")
    if args.out is not None:
        print(
            f"wrote {args.out}"
            + (f" and {result['posture_sweep']['picture']}" if "posture_sweep" in result else "")
        )
    return 0


def _validation_videos(task: str, folder: Path) -> None:
    from manidp.sim.env import BimanualEnv
    from manidp.sim.experts import make_expert
    from manidp.sim.rollout import run_episode
    from manidp.sim.validate import VALIDATION_SEED
    from manidp.viz.video import write_video

    env = BimanualEnv(task, cameras=("angle",))
    try:
        for posture in ("compatible", "incompatible"):
            rec = run_episode(
                env,
                make_expert(task, posture=posture, seed=VALIDATION_SEED),
                VALIDATION_SEED,
                record_images=True,
            )
            write_video(Path(folder) / f"{task}_{posture}.mp4", rec.images["angle"])
    finally:
        env.close()


def _cmd_render(args: argparse.Namespace) -> int:
    from manidp.data.episodes import read_actions_and_attrs
    from manidp.sim.env import BimanualEnv
    from manidp.viz.video import write_video

    actions, attrs = read_actions_and_attrs(args.episode)
    if "task" not in attrs or "seed" not in attrs:
        raise FileFormatError(
            f"{args.episode} has no 'task' and 'seed' attributes: it was not recorded by manidp demos"
        )
    env = BimanualEnv(attrs["task"], cameras=(args.camera,), image_size=(args.height, args.width))
    try:
        obs, _ = env.reset(seed=int(attrs["seed"]))
        frames = [obs["images"][args.camera]]
        for action in actions:
            obs, _, _, _, info = env.step(action)
            frames.append(obs["images"][args.camera])
    finally:
        env.close()
    write_video(args.out, np.asarray(frames))
    print(
        f"wrote {args.out}: {len(frames)} frames at 10 Hz; replay success {info['success']} "
        f"(recorded {attrs.get('success')})"
    )
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from manidp.train import TrainConfig, train
    from manidp.train.trainer import make_accelerator

    if args.policy == "gmr":
        return _train_gmr(args)
    manidp = _manidp_parts(args) if args.policy == "manidp" else None  # checked before any step
    overrides = {}
    if args.down_dims:
        overrides["down_dims"] = tuple(args.down_dims)
    if args.cameras:
        overrides["cameras"] = tuple(args.cameras)
    if args.policy == "act" and args.lr is not None:
        overrides["optimizer_lr"] = args.lr  # ACT's own optimiser preset takes the peak rate
    cfg = TrainConfig(
        policy="act" if args.policy == "act" else "dp",
        data=args.data,
        out=args.out,
        preset=args.preset,
        steps=args.steps,
        batch_size=args.batch_size,
        seed=args.seed,
        robot=args.robot,
        kind=args.kind,
        checkpoint_every=args.checkpoint_every,
        log_every=args.log_every,
        warmup_steps=args.warmup_steps,
        lr=1e-4 if args.lr is None else args.lr,
        policy_overrides=overrides,
    )
    accelerator = make_accelerator()
    start = time.perf_counter()
    policy = train(cfg, resume=args.resume, accelerator=accelerator, overwrite=args.overwrite)
    if not accelerator.is_main_process:
        return 0
    if manidp is not None:
        from manidp.policies.manidp import ManiDPPolicy

        profile, robot, guidance = manidp
        ManiDPPolicy.from_diffusion(policy, profile, robot, guidance).save_pretrained(args.out / "policy")
    print(
        f"trained {cfg.steps} steps in {time.perf_counter() - start:.0f} s on {accelerator.num_processes} "
        f"process(es); {args.policy.upper() if args.policy != 'manidp' else 'ManiDP'} policy in "
        f"{args.out}/policy, metrics in {args.out}/metrics.jsonl"
    )
    return 0


def _train_gmr(args: argparse.Namespace) -> int:
    """`train --policy gmr`: fit the GMM-GMR baseline (seconds; no network, no checkpoint)."""
    from manidp.policies.gmr import fit_gmr_policy

    start = time.perf_counter()
    policy = fit_gmr_policy(args.data, None if args.components == 0 else args.components, out=args.out)
    print(
        f"fitted GMM-GMR with K = {policy.gmm.n_components} in {time.perf_counter() - start:.1f} s; "
        f"policy in {args.out}/policy, fit summary in {args.out}/fit_summary.json"
    )
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    import logging

    from manidp.deploy.server import PolicyServer, ServerConfig
    from manidp.policies.loading import load_policy
    from manidp.policies.safety import SafetyLimits
    from manidp.robot.dual_arm import DualArm

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    policy = load_policy(args.policy)
    robot = args.robot or getattr(policy, "robot", None)
    if robot is None:
        raise InvalidInputError("--robot is needed for the safety limits (the policy folder names none)")
    limits = SafetyLimits.for_robot(robot, max_step=None if args.max_step == 0 else args.max_step)
    config = ServerConfig(host=args.host, port=args.port, robot=robot, seed=args.seed)
    server = PolicyServer(policy, limits, config)
    seconds = server.warm_up(DualArm.named(robot).home.numpy())
    print(
        f"serving {policy.name} from {args.policy} on tcp://{args.host}:{server.port} (robot {robot}, "
        f"max step {limits.max_step} rad; warm-up {seconds:.1f} s); Ctrl-C stops",
        flush=True,
    )
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        server.stop()
    return 0


def _cmd_convert(args: argparse.Namespace) -> int:
    from manidp.data.formats import load_recorded
    from manidp.data.lerobot import write_lerobot_v3

    episodes = load_recorded(args.data, args.format, cameras=None)
    if args.fps is not None:
        episodes = [e.downsample(args.fps) for e in episodes]
    if args.to == "lerobot":
        write_lerobot_v3(episodes, args.out, task=args.task, robot_type=args.robot)
    else:
        for i, e in enumerate(episodes):
            _write_native(e, args.out / f"episode_{i:04d}.hdf5")
    print(f"converted {len(episodes)} episodes of {args.data} to {args.to} in {args.out}")
    return 0


def _write_native(e, path: Path) -> None:
    """One recorded episode as a native HDF5 episode (qpos, qvel, action and what else it has)."""
    from manidp.data.episodes import write_episode

    extra = {"/observations/object_state": e.object_state}
    if e.bme is not None:
        extra["/observations/bme"] = e.bme
    if e.effort is not None:
        extra["/observations/effort"] = e.effort
    for cam, frames in e.images.items():
        extra[f"/observations/images/{cam}"] = frames
    attrs = {k: v for k, v in e.attrs.items() if isinstance(v, str | int | float | bool)}
    write_episode(path, e.qpos, qvel=e.qvel, action=e.action, fps=e.fps, attrs=attrs, extra=extra)


def _manidp_parts(args: argparse.Namespace):
    """(profile, robot, GuidanceConfig) of `train --policy manidp`, loaded and checked up front."""
    from manidp.learning import SPDGMM
    from manidp.policies.guidance import GuidanceConfig
    from manidp.robot.dual_arm import DualArm

    if args.profile is None:
        raise InvalidInputError(
            "--policy manidp needs --profile FILE (the SPD-GMR profile from `manidp fit-bme`)"
        )
    profile = SPDGMM.load(args.profile)
    if profile.dim != 3:
        raise InvalidInputError(f"--profile {args.profile} models {profile.dim}x{profile.dim} BMEs, not 3x3")
    fitted_for = profile.metadata.get("robot")
    if args.robot is not None and fitted_for is not None and fitted_for != args.robot:
        raise InvalidInputError(
            f"--profile {args.profile} was fitted for robot {fitted_for!r}, not --robot {args.robot!r}"
        )
    robot = args.robot or fitted_for or "aloha"
    kind = profile.metadata.get("kind", args.kind)
    if robot not in ROBOTS or kind not in ("bam", "brm"):
        raise InvalidInputError(
            f"--profile {args.profile} names robot {robot!r} / kind {kind!r}; expected a robot of "
            f"{list(ROBOTS)} and kind bam or brm"
        )
    DualArm.named(robot)
    return profile, robot, GuidanceConfig(scale=args.scale, kind=kind)


def _cmd_eval(args: argparse.Namespace) -> int:
    from functools import partial

    from manidp.eval import EvalConfig, evaluate_policy
    from manidp.policies import load_policy

    changes = {k: v for k, v in (("scale", args.scale), ("variant", args.variant)) if v is not None}
    factory = partial(load_policy, args.policy, guidance=args.guidance, profile=args.profile, **changes)
    probe = factory()  # fail here, with the folder's own error, before any episode runs
    label = probe.name if not changes else f"{probe.name}-" + "-".join(f"{k}{v}" for k, v in changes.items())
    cfg = EvalConfig(
        policy_source=_policy_source(args),
        task=args.task,
        episodes=args.episodes,
        out=args.out,
        workers=args.workers,
        video=args.video,
        camera=args.camera,
        cameras=tuple(probe.config.cameras),
        image_size=tuple(probe.config.image_size),
        label=label,
    )
    summary = evaluate_policy(factory, cfg)
    if args.json:
        print(json.dumps(summary))
        return 0
    tci, dist = summary["tci_mean"], summary.get("bme_distance_mean")
    print(
        f"{label} on {args.task}: MSR {summary['msr']:.2f} over {summary['episodes']} episodes, "
        f"TCI {tci:.3f} ± {summary['tci_std']:.3f}"
        + (
            f", BME distance to the profile {dist:.3f} ± {summary['bme_distance_std']:.3f}"
            if dist is not None
            else ""
        )
        + f"; episodes.jsonl and summary.json in {args.out}"
    )
    return 0


def _policy_source(args: argparse.Namespace) -> dict[str, str | None]:
    """What an evaluation's records depend on beyond the policy's name: fingerprints of the policy
    folder's files and of the --profile file, and the guidance switch."""
    from manidp.utils.io import files_fingerprint

    files = sorted(p for p in Path(args.policy).iterdir() if p.is_file() and not p.name.startswith("."))
    return {
        "policy_files_sha256": files_fingerprint(files),
        "profile_sha256": files_fingerprint([args.profile]) if args.profile is not None else None,
        "guidance": args.guidance,
    }


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="manidp", description="ManiDP: manipulability-aware diffusion policy tools.")
    parser.add_argument("--version", action="version", version=f"manidp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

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
    src.add_argument("--data", type=Path, help="folder of HDF5 episodes (the expert demonstrations)")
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
        default="best-tci:5",
        help="with --data: best-tci:K (default best-tci:5, as the paper's five), first:K or all",
    )
    p.add_argument("--episodes", nargs="+", default=None, help="with --data: these episode files instead")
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

    p = sub.add_parser(
        "synth-episode",
        help="write a synthetic bimanual joint trajectory (ALOHA HDF5 layout)",
        description="A smooth joint trajectory around the robot's home posture, 10 Hz.",
    )
    p.add_argument(
        "--robot", default="aloha", choices=["aloha", "nova2_xtrainer"], help="robot (default aloha)"
    )
    p.add_argument("--steps", type=_at_least_two, default=100, help="steps at 10 Hz, >= 2 (default 100)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    p.add_argument("--out", type=Path, required=True, help="output .hdf5 file")
    p.set_defaults(func=_cmd_synth_episode)

    p = sub.add_parser(
        "analyze",
        help="bimanual manipulability (BAM/BRM, TCI) of an episode, with pictures",
        description="Reads /observations/qpos of an episode in the ALOHA HDF5 layout and writes the "
        "ellipsoid "
        "and TCI per step (CSV, JSON) and pictures.",
    )
    p.add_argument("episode", type=Path, help="episode file (.hdf5, ALOHA layout)")
    p.add_argument(
        "--robot", default="aloha", choices=["aloha", "nova2_xtrainer"], help="robot (default aloha)"
    )
    p.add_argument(
        "--kind",
        default="bam",
        choices=["bam", "brm"],
        help="bam: symmetric tasks, world frame; brm: asymmetric tasks, left end-effector frame",
    )
    p.add_argument(
        "--direction",
        type=_parse_direction,
        action="append",
        metavar="X,Y,Z[:KIND]",
        help="a task direction for TCI, kind velocity (default) or force; repeatable "
        "(default: x, y, z, velocity)",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.set_defaults(func=_cmd_analyze)

    p = sub.add_parser(
        "demos",
        help="record successful scripted demonstrations of a simulated task (HDF5 episodes)",
        description="Runs the task's scripted expert with a posture drawn per episode and keeps the "
        "successful episodes; resumable (existing episodes are kept).",
    )
    p.add_argument("--task", required=True, help="task name (e.g. box_lifting)")
    p.add_argument("--n", type=positive_int, default=100, help="successful episodes to record (default 100)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--workers", type=positive_int, default=1, help="parallel processes (default 1)")
    p.add_argument("--cameras", nargs="*", default=[], help="cameras to record (e.g. top angle)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="first episode seed (default 0)")
    p.add_argument(
        "--posture",
        choices=["mixed", "compatible", "incompatible"],
        default="mixed",
        help="the expert's posture range: mixed [0, 1] as teleoperators vary (default), or only the "
        "compatible [0, 0.25] / incompatible [0.75, 1] end",
    )
    p.set_defaults(func=_cmd_demos)

    p = sub.add_parser(
        "validate-task",
        help="does posture decide success? experts, idle, random walk, replay; mechanism checks",
        description="Success rates and mean TCI of the compatible expert, the incompatible expert, a "
        "do-nothing policy, a random walk of the setpoints and open-loop replays of recorded "
        "demonstrations, on fixed seeds; with --mechanism also the posture sweep, the capacity rescue "
        "(the task's deciding limit raised tenfold) and the measured torque / speed demand.",
    )
    p.add_argument("task", help="task name (e.g. box_lifting)")
    p.add_argument(
        "--episodes", type=positive_int, default=50, help="seeded episodes per policy (default 50)"
    )
    p.add_argument(
        "--replays", type=positive_int, default=10, help="demonstrations recorded and replayed (default 10)"
    )
    p.add_argument(
        "--mechanism", action="store_true", help="also run posture_sweep, capacity_rescue and demand"
    )
    p.add_argument(
        "--sweep-seeds", type=int, default=10, help="seeds per posture bin of the sweep (default 10)"
    )
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="write the report to this JSON file (and the sweep picture next to it, STEM_posture_sweep.png)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--video", type=Path, default=None, help="also write videos of both experts to this folder"
    )
    p.set_defaults(func=_cmd_validate_task)

    p = sub.add_parser(
        "eval",
        help="roll a trained policy out on a task over fixed seeds (MSR, TCI, BME distance)",
        description="Closed-loop rollouts on seeds 30000, 30001, ...: per-episode JSONL (resumable: "
        "a rerun skips finished episodes), summary.json, summary.png and optional videos.",
    )
    p.add_argument("--task", required=True, help="task name (e.g. box_lifting)")
    p.add_argument("--policy", type=Path, required=True, help="policy folder (DP or ManiDP, from train)")
    p.add_argument(
        "--guidance",
        choices=["on", "off"],
        default=None,
        help="switch manipulability guidance (default: as saved; off = DP from the same weights)",
    )
    p.add_argument(
        "--scale", type=nonnegative_float, default=None, help="guidance scale lambda >= 0 (default: as saved)"
    )
    p.add_argument("--variant", choices=["mean", "eps"], default=None, help="guidance form (default: saved)")
    p.add_argument(
        "--profile", type=Path, default=None, help="SPD-GMR profile JSON to guide a DP folder with"
    )
    p.add_argument("--episodes", type=positive_int, default=50, help="seeded episodes (default 50)")
    p.add_argument("--workers", type=positive_int, default=1, help="parallel worker processes (default 1)")
    p.add_argument(
        "--video",
        type=nonnegative_int,
        nargs="?",
        const=3,
        default=0,
        help="record the first N episodes (bare: 3)",
    )
    p.add_argument("--camera", default="angle", help="camera of the videos (default angle)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=_cmd_eval)

    p = sub.add_parser(
        "serve",
        help="serve a policy to a robot's control loop (ZeroMQ + msgpack; manidp.client.PolicyClient)",
        description="One client at a time; every action passes the robot's joint limits, a maximum "
        "joint step per control period and NaN rejection, and the reply says which applied.",
    )
    p.add_argument("--policy", type=Path, required=True, help="policy folder (DP, ManiDP, ACT or GMR)")
    p.add_argument(
        "--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)"
    )
    p.add_argument(
        "--port", type=nonnegative_int, default=8765, help="TCP port (default 8765; 0 picks a free one)"
    )
    p.add_argument(
        "--robot", choices=ROBOTS, default=None, help="robot of the safety limits (default: the policy's)"
    )
    p.add_argument(
        "--max-step",
        type=nonnegative_float,
        default=0.17,
        help="largest arm joint change per control period, rad (default 0.17; 0 turns it off)",
    )
    p.add_argument("--seed", type=int, default=0, help="sampling seed of each episode (default 0)")
    p.set_defaults(func=_cmd_serve)

    p = sub.add_parser(
        "convert",
        help="convert episodes between HDF5 (native / ALOHA) and LeRobot v3.0",
        description="Reads any format manidp reads (detected, or --format) and writes a LeRobot v3.0 "
        "dataset (--to lerobot) or native HDF5 episodes (--to hdf5); state and action are lossless.",
    )
    p.add_argument("--data", type=Path, required=True, help="folder of HDF5 episodes or a LeRobot dataset")
    p.add_argument(
        "--format", choices=["hdf5", "lerobot"], default=None, help="input format (default: detected)"
    )
    p.add_argument("--to", choices=["lerobot", "hdf5"], required=True, help="output format")
    p.add_argument(
        "--fps", type=positive_float, default=None, help="downsample to this rate, e.g. 10 (default: keep)"
    )
    p.add_argument("--task", default=None, help="task description for LeRobot (default: the episodes')")
    p.add_argument("--robot", default=None, help="robot_type recorded in LeRobot's info.json")
    p.add_argument("--out", type=Path, required=True, help="output folder (must not exist for lerobot)")
    p.set_defaults(func=_cmd_convert)

    p = sub.add_parser(
        "render",
        help="replay a recorded episode with a camera and write an mp4",
        description="Replays the actions of an episode recorded by `manidp demos` from its seed.",
    )
    p.add_argument("episode", type=Path, help="episode file (.hdf5)")
    p.add_argument("--out", type=Path, required=True, help="output video (.mp4)")
    p.add_argument("--camera", default="angle", help="camera (default angle)")
    p.add_argument("--height", type=positive_int, default=240, help="image height in pixels (default 240)")
    p.add_argument("--width", type=positive_int, default=320, help="image width in pixels (default 320)")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser(
        "train",
        help="train the diffusion policy on a folder of HDF5 episodes (EMA, checkpoints, resume)",
        description="AdamW, cosine LR with warm-up, EMA of the weights, validation loss, atomic checkpoints.",
    )
    p.add_argument("--data", type=Path, required=True, help="folder of .hdf5 episodes (ALOHA layout)")
    p.add_argument(
        "--out", type=Path, required=True, help="output folder (checkpoint/, policy/, metrics.jsonl)"
    )
    p.add_argument(
        "--policy",
        default="dp",
        choices=["dp", "manidp", "act", "gmr"],
        help="dp; manidp (the same training, saved with --profile and guidance settings); act (the "
        "CVAE action-chunking transformer); gmr (the classical GMM-GMR, fitted in seconds) (default dp)",
    )
    p.add_argument(
        "--components", type=int, default=5, help="gmr: Gaussian components (default 5; 0 chooses by BIC)"
    )
    p.add_argument("--profile", type=Path, default=None, help="SPD-GMR profile JSON (for --policy manidp)")
    p.add_argument(
        "--scale", type=nonnegative_float, default=0.5, help="guidance scale lambda for manidp (default 0.5)"
    )
    p.add_argument("--preset", default="cpu", choices=["cpu", "paper"], help="network size (default cpu)")
    p.add_argument(
        "--down-dims",
        type=positive_int_list,
        default=None,
        help="UNet widths overriding the preset, e.g. 32,64",
    )
    p.add_argument(
        "--cameras",
        nargs="+",
        default=None,
        help="cameras the policy sees (ResNet-18 encoders; default none)",
    )
    p.add_argument("--steps", type=positive_int, default=2000, help="optimisation steps (default 2000)")
    p.add_argument(
        "--batch-size",
        type=positive_int,
        default=128,
        help="global batch size, split over processes (default 128)",
    )
    p.add_argument(
        "--lr",
        type=positive_float,
        default=None,
        help="peak learning rate (default 1e-4; act: its preset 1e-5)",
    )
    p.add_argument("--warmup-steps", type=nonnegative_int, default=500, help="LR warm-up steps (default 500)")
    p.add_argument(
        "--checkpoint-every", type=positive_int, default=500, help="steps between checkpoints (default 500)"
    )
    p.add_argument(
        "--log-every", type=positive_int, default=50, help="steps between metrics rows (default 50)"
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--robot",
        default=None,
        choices=ROBOTS,
        help="robot to compute BMEs for files that lack them (e.g. aloha)",
    )
    p.add_argument(
        "--kind", default="bam", choices=["bam", "brm"], help="BME kind for such files (default bam)"
    )
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--resume", action="store_true", help="continue from OUT/checkpoint (with the same settings)"
    )
    group.add_argument(
        "--overwrite",
        action="store_true",
        help="start afresh in an OUT that holds an earlier run's checkpoint (removes it and its metrics)",
    )
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser(
        "demo",
        help="run the main job on its small default (profile-learning benchmark)",
        description="Synthetic demonstrations -> SPD-GMR and flat GMM-GMR -> MRA table and pictures.",
    )
    p.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    p.add_argument(
        "--demos",
        type=positive_int,
        default=5,
        help="demonstrations per scenario (default 5, as in the paper)",
    )
    p.add_argument(
        "--components", type=positive_int, default=5, help="GMM components (default 5, as in the paper)"
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    p.add_argument("--no-plots", action="store_true", help="skip the pictures")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; its exit status. Expected failures (bad input, unreadable or unwritable
    files: ManidpError and OSError) print one line `manidp COMMAND: error: ...` and return 2; an
    interrupt returns 130; any other exception is a bug and keeps its traceback."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ManidpError as err:
        return _fail(args.command, str(err))
    except OSError as err:
        return _fail(args.command, _os_message(err))
    except KeyboardInterrupt:
        print(f"manidp {args.command}: interrupted", file=sys.stderr)
        return 130


def _fail(command: str, message: str) -> int:
    one_line = " ".join(message.split())
    print(f"manidp {command}: error: {one_line}", file=sys.stderr)
    return 2


def _os_message(err: OSError) -> str:
    """'PATH: reason' for an OSError (the path it names, the system's reason)."""
    where = " -> ".join(str(f) for f in (err.filename, err.filename2) if f is not None)
    reason = err.strerror or str(err)
    return f"{where}: {reason}" if where else reason


if __name__ == "__main__":
    sys.exit(main())
