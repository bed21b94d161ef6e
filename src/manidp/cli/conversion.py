"""`convert`: episodes between native / ALOHA HDF5 and LeRobot v3.0."""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from manidp.cli.args import ROBOTS, positive_float
from manidp.errors import FileAccessError, InvalidInputError


def _cmd_convert(args: argparse.Namespace) -> int:
    from manidp.data.formats import load_recorded
    from manidp.data.lerobot import write_lerobot_v3

    _check_out(args.out, args.data, args.overwrite)  # before any file is read
    robot = args.robot if args.robot in ROBOTS else None  # --robot is free text for LeRobot
    episodes = load_recorded(args.data, args.format, cameras=None, robot=robot)
    if args.fps is not None:
        episodes = [e.downsample(args.fps) for e in episodes]
    if args.to == "lerobot":
        robot_type = args.robot or _robot_type(episodes)
        _replace_folder(
            args.out, lambda new: write_lerobot_v3(episodes, new, task=args.task, robot_type=robot_type)
        )
    else:

        def write(new: Path) -> None:
            new.mkdir()
            for i, e in enumerate(episodes):
                _write_native(e, new / f"episode_{i:04d}.hdf5")

        _replace_folder(args.out, write)
    print(f"converted {len(episodes)} episodes of {args.data} to {args.to} in {args.out}")
    return 0


def _check_out(out: Path, data: Path, overwrite: bool) -> None:
    """--out must be a new or empty folder, or (with --overwrite) one that does not hold --data."""
    if out.exists() and not out.is_dir():
        raise FileAccessError(f"--out {out} is a file, expected a folder (new or empty)")
    held = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if held and not overwrite:
        raise InvalidInputError(
            f"--out {out} is not empty (it holds {len(held)} entries, e.g. {held[0]}); choose a new or empty "
            "folder, or pass --overwrite to replace its whole contents"
        )
    src, dst = data.resolve(), out.resolve()
    if overwrite and (src == dst or dst in src.parents):
        raise InvalidInputError(f"--out {out} holds --data {data}; --overwrite would delete the input")


def _replace_folder(out: Path, write: Callable[[Path], object]) -> None:
    """Build the new folder beside `out` (`write(new)`), then put it in `out`'s place; an earlier
    `out` is removed only once the new one is complete, so a failed write leaves it as it was."""
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        new = work / "new"
        write(new)
        if out.exists():
            os.replace(out, work / "old")
        os.replace(new, out)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _robot_type(episodes: list) -> str | None:
    """The robot_type a LeRobot source names (the same for all its episodes), else None."""
    named = {e.attrs.get("robot_type") for e in episodes} - {None, ""}
    return named.pop() if len(named) == 1 else None


def _write_native(e, path: Path) -> None:
    """One recorded episode as a native HDF5 episode: qpos, action and what else it has, nothing
    invented. /observations/qvel, which ALOHA's readers expect, is the recorded one or, where the
    source had none, finite differences of qpos marked by the root attribute `qvel_derived`."""
    from manidp.data.episodes import QVEL_DERIVED, write_episode

    extra = {}
    if e.object_state is not None and e.object_state.shape[1]:
        extra["/observations/object_state"] = e.object_state
    if e.bme is not None:
        extra["/observations/bme"] = e.bme
    if e.effort is not None:
        extra["/observations/effort"] = e.effort
    for cam, frames in e.images.items():
        extra[f"/observations/images/{cam}"] = frames
    attrs = {k: v for k, v in e.attrs.items() if isinstance(v, str | int | float | bool)}
    qvel = None if attrs.pop(QVEL_DERIVED, False) else e.qvel  # write_episode derives and marks it
    write_episode(path, e.qpos, qvel=qvel, action=e.action, fps=e.fps, attrs=attrs, extra=extra)


def register(sub: argparse._SubParsersAction) -> None:
    """Add this group's commands to the `manidp` parser."""
    p = sub.add_parser(
        "convert",
        help="convert episodes between HDF5 (native / ALOHA) and LeRobot v3.0",
        description="Reads any format manidp reads (detected, or --format) and writes a LeRobot v3.0 "
        "dataset (--to lerobot, laid out as lerobot 0.4 writes v3.0: float32 columns, per-episode stats, "
        "quantiles) or native HDF5 episodes (--to hdf5). Through manidp's readers state and action are "
        "bit-exact (the LeRobot copy keeps float64 values in meta/manidp_float64.parquet); LeRobot's "
        "tools see float32. Nothing is invented: a qvel derived from qpos is marked (qvel_derived) in "
        "HDF5 and left out of LeRobot.",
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
    p.add_argument(
        "--robot",
        default=None,
        help="robot_type recorded in LeRobot's info.json (default: the LeRobot source's); aloha or "
        "nova2_xtrainer also name the motors",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder: new or empty (or see --overwrite)")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the whole contents of a non-empty --out (once the new data is complete)",
    )
    p.set_defaults(func=_cmd_convert)
