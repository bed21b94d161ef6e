"""`bench` and `demo`: the paper's Tables I and II in simulation, and the main job on its small default.

    manidp bench --preset demo|full [--tasks T1,T2] [--methods act,dp,gmr,manidp] [--trials N]
                 [--device cpu|cuda] [--out DIR] [--workers N] [--threads N] [--ray [ADDRESS]]
    manidp bench --sweep scale=0,0.1,0.25,0.5,1,2 --tasks T1,T2 [--out DIR]
    manidp bench --out DIR --publish DOCS_DIR   (a finished report, compact PNGs, into DOCS_DIR)

Expected failures raise ManidpError (the command's caller prints one line and exits 2); bad flags
are refused by argparse at parse time.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from manidp.bench.config import DEVICES, METHODS, PRESETS, preset
from manidp.cli.args import nonnegative_int, positive_int
from manidp.errors import InvalidInputError
from manidp.sim.tasks import TASKS


def _names(text: str, allowed: tuple[str, ...] | list[str], what: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(","))
    if names == ("all",):
        return tuple(allowed)
    bad = [n for n in names if n not in allowed]
    if not names or bad or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"expected distinct comma-separated {what} of {', '.join(allowed)} (or all), got {text!r}"
        )
    return names


def task_list(text: str) -> tuple[str, ...]:
    """'box_lifting,plate_wiping' -> the task names (or 'all')."""
    return _names(text, list(TASKS), "tasks")


def method_list(text: str) -> tuple[str, ...]:
    """'dp,manidp' -> the method names (or 'all')."""
    return _names(text, METHODS, "methods")


def sweep_spec(text: str) -> list[float]:
    """'scale=0,0.5,1' -> [0.0, 0.5, 1.0]."""
    from manidp.bench.sweep import parse_sweep

    try:
        return parse_sweep(text)
    except InvalidInputError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `bench` and `demo` to the `manidp` parser."""
    add_parser(subparsers)
    p = subparsers.add_parser(
        "demo",
        help="run the main job on its small default: manidp bench --preset demo (box lifting)",
        description="The benchmark's demo preset (box lifting: DP, ManiDP and GMM-GMR, lambda on "
        "validation seeds, the test table and runs/demo/report.html); with --profiles the synthetic "
        "profile-learning benchmark instead (SPD-GMR vs flat GMM-GMR on synthetic BMEs, seconds).",
    )
    p.add_argument("--profiles", action="store_true", help="the synthetic profile benchmark instead")
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default runs/demo, runs/demo_profiles)"
    )
    p.add_argument(
        "--demos", type=positive_int, default=5, help="--profiles: demonstrations per scenario (5)"
    )
    p.add_argument(
        "--components", type=positive_int, default=5, help="--profiles: GMM components (default 5)"
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, help="--profiles: random seed (default 0)")
    p.add_argument("--no-plots", action="store_true", help="--profiles: skip the pictures")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args: argparse.Namespace) -> int:
    if args.profiles:
        from manidp.cli.profiles import run_profile_demo

        out = args.out or Path("runs/demo_profiles")
        return run_profile_demo(out, args.demos, args.components, args.seed, not args.no_plots)
    bench = argparse.Namespace(
        preset="demo", tasks=None, methods=None, trials=None, device="cpu", workers=None, threads=None,
        ray=None, sweep=None, publish=None, out=args.out or Path("runs/demo"),
    )  # fmt: skip
    return run(bench)


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register `bench` on a sub-parser collection (the `manidp` command's); the new parser."""
    p = subparsers.add_parser(
        "bench",
        help="reproduce the paper's Tables I and II in simulation: demos, profiles, training, tuning, eval",
        description="Demonstrations -> expert profiles (5 demos by TCI) -> DP / ACT / GMM-GMR training "
        "(DP and ManiDP share the network) -> ManiDP's guidance (lambda, and the grid's variant, window "
        "and objective) chosen on validation seeds 40000+ -> every method on the same test seeds "
        "30000+ -> results.json, results.csv and the report. Resumable: "
        "finished stages are skipped, interrupted ones resume; other settings in an existing --out are "
        "refused.",
    )
    p.add_argument("--preset", choices=PRESETS, default="demo", help="demo (box lifting, minutes) or full")
    p.add_argument(
        "--tasks", type=task_list, default=None, help="comma-separated tasks (default: the preset's)"
    )
    p.add_argument(
        "--methods",
        type=method_list,
        default=None,
        help="comma-separated of act,dp,gmr,manidp (default: preset's)",
    )
    p.add_argument("--trials", type=positive_int, default=None, help="test episodes per task and method")
    p.add_argument(
        "--device",
        choices=DEVICES,
        default="cpu",
        help="training device; cuda also selects the networks' paper presets (default cpu)",
    )
    p.add_argument("--out", type=Path, default=Path("runs/bench"), help="output folder (default runs/bench)")
    p.add_argument(
        "--workers", type=positive_int, default=None, help="parallel processes (default: the cores)"
    )
    p.add_argument(
        "--threads",
        type=positive_int,
        default=None,
        help="threads per job (default: the cores divided by the jobs that run at once; evaluations 1)",
    )
    p.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="run the jobs as Ray tasks: a cluster address (e.g. auto) or none for a local instance",
    )
    p.add_argument(
        "--sweep",
        type=sweep_spec,
        default=None,
        metavar="scale=L1,L2,...",
        help="instead of the benchmark: ManiDP's validation MSR and TCI against lambda (table and plot)",
    )
    p.add_argument(
        "--publish",
        type=Path,
        default=None,
        metavar="DIR",
        help="instead of running: copy --out's finished report.md, results.csv and pictures (PNGs "
        "with a 64-colour palette) into DIR, e.g. docs/results/full",
    )
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the benchmark (or the sweep) for parsed arguments; the exit status."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    cfg = preset(args.preset, args.device).with_changes(
        tasks=args.tasks,
        methods=args.methods,
        trials=args.trials,
        workers=args.workers,
        threads=args.threads,
        ray=args.ray,
    )
    if args.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise InvalidInputError("--device cuda: torch sees no CUDA device on this machine")
    if args.publish is not None:
        from manidp.bench.publish import publish_report

        written = publish_report(args.out, args.publish)
        size = sum(p.stat().st_size for p in written)
        print(f"published {len(written)} files ({size / 1e6:.2f} MB) from {args.out} into {args.publish}")
        return 0
    start = time.perf_counter()
    if args.sweep is not None:
        from manidp.bench.sweep import format_sweep, run_sweep

        data = run_sweep(cfg, args.out, args.sweep)
        print(format_sweep(data))
        print(
            f"\n{time.perf_counter() - start:.0f} s; wrote {args.out}/sweep/sweep.json, sweep.csv, sweep.png"
        )
        return 0
    from manidp.bench.pipeline import run_bench
    from manidp.bench.results import format_table

    results = run_bench(cfg, args.out)
    print(
        f"\nTable II ({cfg.preset} preset), MSR successes/trials [95% Wilson interval] on test seeds "
        f"{cfg.test_seed}-{cfg.test_seed + cfg.trials - 1}:"
    )
    print(format_table(results))
    report = " and report.md / report.html" if (Path(args.out) / "report.md").exists() else ""
    print(f"\n{time.perf_counter() - start:.0f} s; wrote {args.out}/results.json, results.csv{report}")
    return 0
