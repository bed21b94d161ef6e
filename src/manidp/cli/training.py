"""`train`: DP, ManiDP, ACT (the shared training loop) and GMM-GMR (a fit)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from manidp.cli.args import (
    ROBOTS,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    positive_int_list,
)
from manidp.errors import InvalidInputError


def image_size(text: str) -> tuple[int, int]:
    """'240,320' -> (240, 320): the height and width in pixels, two positive integers."""
    parts = text.split(",")
    try:
        values = tuple(int(v) for v in parts)
    except ValueError:
        values = ()
    if len(values) != 2 or min(values) < 1:
        raise argparse.ArgumentTypeError(
            f"expected the height and width in pixels, two positive integers H,W (e.g. 240,320), got {text!r}"
        )
    return values[0], values[1]


def _cmd_train(args: argparse.Namespace) -> int:
    if args.threads is not None:
        from manidp.utils.threads import limit_threads

        limit_threads(args.threads)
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
    elif args.image_size is not None or args.image_resize is not None:
        flag = "--image-size" if args.image_size is not None else "--image-resize"
        raise InvalidInputError(f"{flag} sets how camera frames are resized: name the cameras with --cameras")
    if args.image_size is not None:
        overrides["image_size"] = args.image_size
    if args.image_resize is not None:
        overrides["image_resize"] = args.image_resize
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
        data_format=args.format,
        log=None if args.log == "none" else args.log,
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
    from manidp.data.formats import detect_format, hdf5_at_policy_rate, load_recorded
    from manidp.data.recorded import POLICY_FPS
    from manidp.policies.gmr import fit_gmr_policy

    start = time.perf_counter()
    fmt = args.format or detect_format(args.data)
    recorded = load_recorded(args.data, fmt, robot=args.robot)  # widths checked as the files are read
    data = args.data
    if not (fmt == "hdf5" and args.data.is_dir() and hdf5_at_policy_rate(args.data)):
        # recordings at another rate or a LeRobot dataset: their actions at the policy rate
        data = [r.downsample(POLICY_FPS).action for r in recorded]
    policy = fit_gmr_policy(data, None if args.components == 0 else args.components, out=args.out)
    print(
        f"fitted GMM-GMR with K = {policy.gmm.n_components} in {time.perf_counter() - start:.1f} s; "
        f"policy in {args.out}/policy, fit summary in {args.out}/fit_summary.json"
    )
    return 0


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


def register(sub: argparse._SubParsersAction) -> None:
    """Add this group's commands to the `manidp` parser."""
    p = sub.add_parser(
        "train",
        help="train the diffusion policy on a folder of HDF5 episodes (EMA, checkpoints, resume)",
        description="AdamW, cosine LR with warm-up, EMA of the weights, validation loss, atomic checkpoints.",
    )
    p.add_argument(
        "--data",
        type=Path,
        required=True,
        help="episodes: a folder of HDF5 episodes (native or ALOHA / X-Trainer) or a LeRobot dataset",
    )
    p.add_argument(
        "--format", choices=["hdf5", "lerobot"], default=None, help="format of --data (default: detected)"
    )
    p.add_argument(
        "--log",
        choices=["none", "tensorboard", "wandb"],
        default="none",
        help="also log the metrics to TensorBoard (OUT/tensorboard) or W&B offline (OUT/wandb); default none",
    )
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
    p.add_argument(
        "--image-size",
        type=image_size,
        default=None,
        metavar="H,W",
        help="with --cameras: the encoders' input in pixels; recorded frames of any size are resized to it "
        "at training, evaluation and serving alike, and the size is saved with the policy (default 240,320: "
        "ALOHA's 480x640 frames halved)",
    )
    p.add_argument(
        "--image-resize",
        choices=["crop", "stretch"],
        default=None,
        help="with --cameras: crop (default) cuts the centred window of H,W's aspect ratio, then resizes "
        "it; stretch resizes the whole frame (distorted where the aspects differ)",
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
        "--threads",
        type=positive_int,
        default=None,
        help="torch / OpenMP / numba threads of this process (default: torch's; with other busy "
        "processes beside it, give each its share of the cores: oversubscribed, a step ran 30x slower)",
    )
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
