"""`convert`: episodes between native / ALOHA HDF5 and LeRobot v3.0."""

from __future__ import annotations

import argparse
from pathlib import Path

from manidp.cli.args import (
    positive_float,
)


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


def register(sub: argparse._SubParsersAction) -> None:
    """Add this group's commands to the `manidp` parser."""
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
