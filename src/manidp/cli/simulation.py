"""`demos`, `validate-task` and `render`: the simulated benchmark tasks."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from manidp.cli.args import (
    nonnegative_int,
    positive_int,
)
from manidp.errors import FileFormatError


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


def register(sub: argparse._SubParsersAction) -> None:
    """Add this group's commands to the `manidp` parser."""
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
