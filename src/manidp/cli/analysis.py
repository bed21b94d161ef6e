"""`synth-episode` and `analyze`: the manipulability of one recorded episode."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from manidp.cli.args import (
    at_least_two,
    nonnegative_int,
    parse_direction,
)
from manidp.errors import InvalidInputError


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
    from manidp.data.formats import detect_format, load_recorded
    from manidp.eval.episode_analysis import AnalysisConfig, analyze_episode, analyze_trajectory

    cfg = AnalysisConfig(robot=args.robot, kind=args.kind)
    if args.direction:
        cfg.directions = [d for d, _ in args.direction]
        cfg.kinds = [k for _, k in args.direction]
    if (args.data is None) == (args.episode is None):
        raise InvalidInputError("name one episode: a positional EPISODE file or --data PATH (not both)")
    if args.episode is not None:
        summary = analyze_episode(args.episode, args.out, cfg)
    else:  # a folder of episodes or a LeRobot dataset: its --index-th episode
        episodes = load_recorded(args.data, args.format or detect_format(args.data))
        if args.index >= len(episodes):
            raise InvalidInputError(f"--index {args.index}: {args.data} holds {len(episodes)} episodes")
        e = episodes[args.index]
        summary = analyze_trajectory(e.qpos, e.fps, args.out, cfg, f"{args.data} episode {args.index}")
    if not args.direction:  # recordings name no task: the TCI is along assumed directions
        print(
            "no --direction given: TCI along x, y and z, speed mattering (the default; name the "
            "task's directions with --direction X,Y,Z[:KIND])",
            file=sys.stderr,
        )
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.out}/bme.csv, analysis.json, ellipsoids.png, eigenvalues.png")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this group's commands to the `manidp` parser."""
    p = sub.add_parser(
        "synth-episode",
        help="write a synthetic bimanual joint trajectory (ALOHA HDF5 layout)",
        description="A smooth joint trajectory around the robot's home posture, 10 Hz.",
    )
    p.add_argument(
        "--robot", default="aloha", choices=["aloha", "nova2_xtrainer"], help="robot (default aloha)"
    )
    p.add_argument("--steps", type=at_least_two, default=100, help="steps at 10 Hz, >= 2 (default 100)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    p.add_argument("--out", type=Path, required=True, help="output .hdf5 file")
    p.set_defaults(func=_cmd_synth_episode)

    p = sub.add_parser(
        "analyze",
        help="bimanual manipulability (BAM/BRM, TCI) of an episode, with pictures",
        description="Reads the joint positions of one episode (an HDF5 file in the ALOHA layout, or "
        "the --index-th episode of a folder of them or of a LeRobot dataset) and writes the ellipsoid "
        "and TCI per step (CSV, JSON) and pictures.",
    )
    p.add_argument("episode", type=Path, nargs="?", default=None, help="episode file (.hdf5, ALOHA layout)")
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        help="instead of EPISODE: episodes folder or LeRobot dataset",
    )
    p.add_argument(
        "--format", choices=["hdf5", "lerobot"], default=None, help="format of the data (default: detected)"
    )
    p.add_argument(
        "--index", type=nonnegative_int, default=0, help="which episode of --data (default 0, the first)"
    )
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
        type=parse_direction,
        action="append",
        metavar="X,Y,Z[:KIND]",
        help="a task direction for TCI, kind velocity (default) or force; repeatable "
        "(default: x, y, z, velocity)",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.set_defaults(func=_cmd_analyze)
