"""`eval`: closed-loop rollouts of a trained policy on fixed seeds."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from manidp.cli.args import (
    ROBOTS,
    nonnegative_float,
    nonnegative_int,
    positive_int,
)
from manidp.errors import InvalidInputError


def _safety(args: argparse.Namespace) -> dict | None:
    """The safety limits of `--safety ROBOT [--max-step RAD]`; `--max-step` alone is refused, as it
    would be ignored."""
    from manidp.policies.safety import DEFAULT_MAX_STEP, SafetyLimits

    if args.safety is None:
        if args.max_step is not None:
            raise InvalidInputError(
                f"--max-step {args.max_step:g} needs --safety ROBOT (the step limit is one of a robot's "
                "safety limits); add e.g. --safety aloha, or drop --max-step"
            )
        return None
    step = DEFAULT_MAX_STEP if args.max_step is None else args.max_step
    return SafetyLimits.for_robot(args.safety, None if step == 0 else step).to_dict()


def _demo_seeds(folder: Path, task: str) -> tuple[int, ...]:
    """The seeds a `manidp demos` folder of `task` was recorded on, in episode order."""
    from manidp.sim.demos import episode_task, existing_episodes

    if not folder.is_dir():
        raise InvalidInputError(f"--seeds-of {folder}: not a folder of demonstrations")
    found = existing_episodes(folder)
    if not found:
        raise InvalidInputError(f"--seeds-of {folder}: no episode_*.hdf5 files there")
    recorded = episode_task(found[0][0])
    if recorded != task:
        raise InvalidInputError(
            f"--seeds-of {folder}: its episodes are of task {recorded!r}, not --task {task!r}"
        )
    return tuple(seed for _, seed in found)


def _cmd_eval(args: argparse.Namespace) -> int:
    if args.seeds_of is not None and args.seed_base is not None:
        raise InvalidInputError("--seeds-of and --seed-base both choose the seeds; give one")
    safety = _safety(args)  # before anything is loaded
    if args.threads is not None:
        from manidp.utils.threads import limit_threads

        limit_threads(args.threads)  # spawned episode workers inherit the environment's share
    from functools import partial

    from manidp.eval import EvalConfig, evaluate_policy
    from manidp.policies import load_policy

    settings = (("scale", args.scale), ("variant", args.variant), ("window", args.window))
    changes = {k: v for k, v in settings if v is not None}
    factory = partial(load_policy, args.policy, guidance=args.guidance, profile=args.profile, **changes)
    probe = factory()  # fail here, with the folder's own error, before any episode runs
    label = probe.name if not changes else f"{probe.name}-" + "-".join(f"{k}{v}" for k, v in changes.items())
    cfg = EvalConfig(
        policy_source=_policy_source(args),
        task=args.task,
        episodes=args.episodes,
        **({} if args.seed_base is None else {"seed_base": args.seed_base}),
        **({} if args.seeds_of is None else {"seed_list": _demo_seeds(args.seeds_of, args.task)}),
        out=args.out,
        workers=args.workers,
        video=args.video,
        camera=args.camera,
        cameras=tuple(probe.config.cameras),
        image_size=tuple(probe.config.image_size),
        label=label,
        safety=safety,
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


def _cmd_demo_error(args: argparse.Namespace) -> int:
    from manidp.data.formats import load_training_episodes
    from manidp.data.layout import layout_width, motor_names
    from manidp.eval.demo_error import demonstration_error, summarize
    from manidp.policies import load_policy
    from manidp.utils.io import write_json_atomic

    policy = load_policy(args.policy)
    cameras = tuple(getattr(policy.config, "cameras", ()))
    episodes = load_training_episodes(args.data, robot=args.robot, cameras=cameras)[: args.episodes]
    names = motor_names(args.robot, layout_width(args.robot))
    results = []
    for i, episode in enumerate(episodes):
        results.append(demonstration_error(policy, episode, seed=args.seed + i))
        print(f"  {Path(episode.path).name}: {results[-1].arm_mean:.3f} rad", file=sys.stderr, flush=True)
    summary = summarize(results, names)
    if args.out is not None:
        write_json_atomic(args.out, summary)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"{policy.name} fed the observations of {len(results)} episodes of {args.data}:")
    print(f"  mean |action - recorded| over the arm joints: {summary['arm_mean_abs_rad']:.3f} rad")
    width = max(len(k) for k in names)
    for name, row in summary["per_joint"].items():
        print(f"  {name:{width}s}  mean {row['mean_abs']:.3f}  max {row['max_abs']:.3f}")
    return 0


def _policy_source(args: argparse.Namespace) -> dict[str, str | None]:
    """What the records depend on beyond the policy's name (`manidp.eval.policy_eval.policy_source`)."""
    from manidp.eval.policy_eval import policy_source

    return policy_source(args.policy, args.profile, args.guidance)


def register(sub: argparse._SubParsersAction) -> None:
    """Add this group's commands to the `manidp` parser."""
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
    p.add_argument(
        "--variant",
        choices=["mean", "eps", "tweedie"],
        default=None,
        help="guidance form: mean (the paper's), eps, tweedie (on x0_hat) (default: saved)",
    )
    p.add_argument(
        "--window",
        type=positive_int,
        default=None,
        help="guide only the last K denoising steps (default: as saved; the paper guides all)",
    )
    p.add_argument(
        "--profile", type=Path, default=None, help="SPD-GMR profile JSON to guide a DP folder with"
    )
    p.add_argument("--episodes", type=positive_int, default=50, help="seeded episodes (default 50)")
    p.add_argument(
        "--seed-base",
        type=nonnegative_int,
        default=None,
        help="first episode seed (default: the test seeds, 30000; choose settings on others, e.g. the "
        "bench's validation seeds from 40000)",
    )
    p.add_argument(
        "--seeds-of",
        type=Path,
        default=None,
        metavar="DEMOS",
        help="instead: the seeds a `manidp demos` folder was recorded on, the first --episodes of "
        "them (the policy's own training seeds: does it reproduce what it was trained on?)",
    )
    p.add_argument(
        "--safety",
        choices=ROBOTS,
        default=None,
        help="apply this robot's safety limits to every action, as `manidp serve` does (e.g. aloha); "
        "the records say where a limit changed an action (default: off)",
    )
    p.add_argument(
        "--max-step",
        type=nonnegative_float,
        default=None,
        help="with --safety (refused without it): largest arm joint change per control period, rad "
        "(default 0.17; 0: off)",
    )
    p.add_argument("--workers", type=positive_int, default=1, help="parallel worker processes (default 1)")
    p.add_argument(
        "--threads",
        type=positive_int,
        default=None,
        help="torch / OpenMP / numba threads of each episode process (default: torch's; with other busy "
        "processes beside it, give each its share of the cores: oversubscribed, a step ran 30x slower)",
    )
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
        "demo-error",
        help="feed recorded episodes' observations to a policy: how far are its actions from theirs?",
        description="Teacher-forced replay: each episode's observations go to the policy step by step and "
        "its actions are compared with the recorded ones, per joint (rad; grippers in opening units). "
        "A policy already off here has not learned its demonstrations; one that matches them here but "
        "fails in closed loop fails by compounding error.",
    )
    p.add_argument("--policy", type=Path, required=True, help="policy folder (from train)")
    p.add_argument("--data", type=Path, required=True, help="episodes: an HDF5 folder or a LeRobot dataset")
    p.add_argument("--episodes", type=positive_int, default=20, help="the first N episodes (default 20)")
    p.add_argument("--robot", choices=ROBOTS, default="aloha", help="the robot of the data (default aloha)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="sampling seed of the first episode")
    p.add_argument("--out", type=Path, default=None, help="also write the summary to this JSON file")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=_cmd_demo_error)
