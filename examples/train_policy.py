"""Train DP (the network ManiDP guides) or ACT on your own demonstrations, any format manidp reads.

    python examples/train_policy.py --data DATA --robot aloha --kind bam --out DIR [--policy act] [--steps N]

The episodes are brought to the policy rate (10 Hz), written as native HDF5 episodes in
DIR/episodes (BMEs computed on the robot), and trained with `manidp.train` (checkpoints and
resume in DIR/train). Guide the result with a profile: `load_policy(DIR/train/policy,
guidance="on", profile="profile.json")`, or serve it: `manidp serve --policy DIR/train/policy`.
"""

import argparse
from pathlib import Path

from manidp.data.episodes import write_episode
from manidp.data.formats import load_recorded
from manidp.data.recorded import compute_bme
from manidp.train import TrainConfig, train

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--data", type=Path, required=True)
parser.add_argument("--robot", default="aloha")
parser.add_argument("--kind", choices=["bam", "brm"], default="bam")
parser.add_argument("--policy", choices=["dp", "act"], default="dp")
parser.add_argument("--steps", type=int, default=8000)
parser.add_argument("--batch-size", type=int, default=64)
parser.add_argument("--down-dims", default=None, help="smaller UNet for a quick try, e.g. 16,32")
parser.add_argument("--out", type=Path, required=True)
args = parser.parse_args()

for i, e in enumerate(load_recorded(args.data)):
    e = e.downsample(10.0)
    bme = e.bme if e.bme is not None else compute_bme(e.qpos, args.robot, args.kind, e.source)
    extra = {"/observations/object_state": e.object_state, "/observations/bme": bme}
    write_episode(
        args.out / "episodes" / f"episode_{i:04d}.hdf5", e.qpos, qvel=e.qvel, action=e.action, extra=extra
    )
overrides = {"down_dims": tuple(int(v) for v in args.down_dims.split(","))} if args.down_dims else {}
cfg = TrainConfig(
    data=args.out / "episodes",
    out=args.out / "train",
    policy=args.policy,
    steps=args.steps,
    batch_size=args.batch_size,
    lr=3e-4,
    warmup_steps=min(300, args.steps // 10),
    robot=args.robot,
    kind=args.kind,
    policy_overrides=overrides,
)
resume = (cfg.out / "checkpoint").exists()
policy = train(cfg, resume=resume, progress=False)
print(f"trained {policy.name} for {args.steps} steps -> {cfg.out / 'policy'}")
