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
from manidp.errors import FileFormatError, InvalidInputError

VIDEO_SEED = 24_000  # the validation videos' seeds, apart from every seed the report uses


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
        length=args.length,
    )
    start = time.perf_counter()
    summary = generate_demos(cfg)
    summary["seconds"] = round(time.perf_counter() - start, 1)
    print(json.dumps(summary, indent=2))
    return 0 if summary["episodes"] >= args.n else 1


def _cmd_validate_task(args: argparse.Namespace) -> int:
    from manidp.sim.validate import ValidationConfig, validate_task, validity_table
    from manidp.utils.io import write_json_atomic, write_text_atomic

    tasks = _task_names(args.task)
    if args.out is not None and len(tasks) > 1:
        raise InvalidInputError("--out names one JSON file: with several tasks use --out-dir")
    for task in tasks:
        cfg = ValidationConfig(
            task=task,
            episodes=args.episodes,
            replays=args.replays,
            other_seeds=args.other_seeds,
            mean_episodes=args.mean_episodes,
            mixed=args.mixed,
            grid_seeds=args.grid_seeds,
            mechanism=args.mechanism,
            workers=args.workers,
            seed_offset=args.seed_offset,
        )
        start = time.perf_counter()
        result = validate_task(cfg, progress=not args.json)
        result["seconds"] = round(time.perf_counter() - start, 1)
        if args.video:
            result["videos"] = [str(p) for p in _validation_videos(task, args.video, args.seed_offset)]
        out = args.out if args.out is not None else (args.out_dir / f"{task}.json" if args.out_dir else None)
        pictures = []
        if out is not None:
            from manidp.viz.sweep import plot_posture_sweep, plot_validity_grid

            out.parent.mkdir(parents=True, exist_ok=True)
            sweep = out.with_name(f"{out.stem}_posture_sweep.png")
            grid = out.with_name(f"{out.stem}_grid.png")
            result["posture_sweep"]["picture"] = sweep.name
            result["grid"]["picture"] = grid.name
            plot_posture_sweep(result["posture_sweep"], sweep, task)
            plot_validity_grid(result["grid"], grid, task)
            pictures = [sweep, grid]
            write_json_atomic(out, result)
        if args.json:
            print(json.dumps(result))
            continue
        _print_validation(task, args, result)
        if out is not None:
            print(f"wrote {out}, " + ", ".join(str(p) for p in pictures))
    if args.out_dir is not None:
        # every report in the folder, those of earlier runs too (one task at a time builds the table)
        table = args.out_dir / "validity.md"
        write_text_atomic(table, validity_table(_reports_in(args.out_dir)))
        if not args.json:
            print(f"wrote {table}")
    return 0


def _reports_in(folder: Path) -> list[dict]:
    """The validation reports (TASK.json with a "criteria" entry) in `folder`, by task name."""
    reports = []
    for path in sorted(folder.glob("*.json")):
        try:
            report = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(report, dict) and "criteria" in report and "task" in report:
            reports.append(report)
    return reports


def _task_names(names: list[str]) -> list[str]:
    from manidp.sim.tasks import TASKS

    tasks = sorted(TASKS) if names == ["all"] else names
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        raise InvalidInputError(f"unknown task(s) {unknown}; expected 'all' or some of {sorted(TASKS)}")
    return tasks


def _print_validation(task: str, args: argparse.Namespace, result: dict) -> None:
    print(f"{task} ({result['version']}): {args.episodes} seeded episodes per policy ({result['seconds']} s)")
    for key in ("compatible", "incompatible", "idle", "random_walk"):
        print(f"  {key:12s} {result[key]:.2f}   mean TCI {result['tci'][key]:.3f}")
    det, other, mean = result["determinism"], result["replay_other_seeds"], result["replay_mean"]
    print(f"  replay on its own seed (determinism): agreement {det['agreement']:.2f} of {det['replays']}")
    print(f"  replay on other seeds: {other['success']:.2f} of {other['episodes']}")
    print(
        f"  per-step mean of {mean['demonstrations']} demonstrations: {mean['success']:.2f} "
        f"of {mean['episodes']}"
    )
    mixed = result["mixed"]
    print(
        f"  mixed demonstrations: {mixed['kept']} of {mixed['episodes']} kept; kept posture std "
        f"{_fmt(mixed['kept_posture_std'])}, share with s > 0.5 {_fmt(mixed['kept_less_compatible'])}"
    )
    for name, spread in result["spread"].items():
        if spread.get("demonstrations"):
            print(
                f"  spread ({name}): joint targets {spread['joint_target_std_rad']:.3f} rad, length "
                f"{spread['length_mean']:.1f} +- {spread['length_std']:.1f} "
                f"({spread['length_min']}-{spread['length_max']} steps)"
            )
    grid = result["grid"]
    print(
        f"  success grid, posture (rows) x {grid['difficulty_name']} "
        + " ".join(f"{d:.3g}" for d in grid["difficulty"])
    )
    for s, row in zip(grid["postures"], grid["success"], strict=True):
        print(f"    s={s:.1f}  " + " ".join(f"{x:.2f}" for x in row))
    if "capacity_rescue" in result:
        rescue, demand = result["capacity_rescue"], result["demand"]
        print(
            f"  capacity rescue ({rescue['limit']} limit x{rescue['scale']:g}): incompatible expert "
            f"{rescue['success']:.2f}"
        )
        key = demand["limit"]
        print(f"  demand: {demand['kinds']} {demand['demands']}; peak {key} / limit per joint (mean)")
        for expert in ("compatible", "incompatible"):
            fractions = " ".join(f"{f:.2f}" for f in demand[expert][f"peak_{key}_fraction_of_limit"])
            print(f"    {expert:12s} {fractions}  at the limit: {demand[expert][f'{key}_saturated_joints']}")
    failed = [k for k, c in result["criteria"].items() if not c["holds"]]
    print("  valid: yes" if result["valid"] else f"  valid: no ({', '.join(failed)} fail)")


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def _validation_videos(task: str, folder: Path, seed_offset: int = 0) -> list[Path]:
    """The compatible and the incompatible expert on three seeds (`VIDEO_SEED` + `seed_offset` + i),
    from the "angle" camera: placement varies between seeds and each expert adapts to it."""
    from manidp.sim.env import BimanualEnv
    from manidp.sim.experts import make_expert
    from manidp.sim.rollout import run_episode
    from manidp.viz.video import write_video

    written = []
    env = BimanualEnv(task, cameras=("angle",))
    try:
        for seed in range(VIDEO_SEED + seed_offset, VIDEO_SEED + seed_offset + 3):
            for posture in ("compatible", "incompatible"):
                rec = run_episode(
                    env, make_expert(task, posture=posture, seed=seed), seed, record_images=True
                )
                outcome = "success" if rec.success else "failure"
                path = Path(folder) / f"{task}_{seed}_{posture}_{outcome}.mp4"
                written.append(write_video(path, rec.images["angle"]))
    finally:
        env.close()
    return written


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
    p.add_argument(
        "--length",
        choices=["done", "episode"],
        default="done",
        help="done (default): stop when the expert's last phase ends (lengths vary as teleoperated "
        "ones do); episode: cover the task's whole episode, the expert keeping to its last phase, "
        "kept if it succeeds at the last step, as a policy is judged",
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
    p.add_argument("task", nargs="+", help="task name(s) (e.g. box_lifting), or all")
    p.add_argument(
        "--episodes", type=positive_int, default=50, help="seeded episodes per policy (default 50)"
    )
    p.add_argument(
        "--replays", type=positive_int, default=10, help="demonstrations recorded and replayed (default 10)"
    )
    p.add_argument(
        "--other-seeds",
        type=positive_int,
        default=2,
        help="other seeds each recorded demonstration is replayed on (default 2)",
    )
    p.add_argument(
        "--mean-episodes",
        type=positive_int,
        default=20,
        help="seeds the per-step mean of the demonstrations is replayed on (default 20)",
    )
    p.add_argument(
        "--mixed", type=positive_int, default=50, help="mixed-posture demonstrations tried (default 50)"
    )
    p.add_argument(
        "--grid-seeds",
        type=positive_int,
        default=2,
        help="seeds per cell of the posture x demand grid (default 2)",
    )
    p.add_argument("--mechanism", action="store_true", help="also run capacity_rescue and demand")
    p.add_argument(
        "--seed-offset",
        type=int,
        default=0,
        help="add this multiple of 100000 to every seed: fresh seeds for a task revalidated after a fix "
        "(default 0)",
    )
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="write the report to this JSON file, with the pictures STEM_posture_sweep.png and "
        "STEM_grid.png beside it",
    )
    p.add_argument(
        "--out-dir",
        type=Path,
        default=None,
        help="write TASK.json and its pictures per task into this folder, and the table validity.md",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object per task")
    p.add_argument(
        "--video",
        type=Path,
        default=None,
        help="also write videos of both experts on three seeds to this folder",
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
