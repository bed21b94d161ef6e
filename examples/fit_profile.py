"""Fit the expert manipulability profile (SPD-GMM / SPD-GMR) from your demonstrations.

    python examples/fit_profile.py --data DATA [--robot aloha] [--kind brm] [--demos 5] --out profile.json

The paper learns the profile from five demonstrations of good postures: pass the ones you trust
(here the first --demos of DATA). The profile JSON is what ManiDP's guidance steers toward
(`manidp train --policy manidp --profile profile.json`, or `load_policy(dp_folder, guidance="on",
profile=...)`). Prints the MRA of each demonstration's reproduction.
"""

import argparse
from pathlib import Path

import numpy as np
import torch

from manidp.data.formats import load_training_episodes
from manidp.learning import SPDGMM
from manidp.manipulability import mra

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--data", type=Path, required=True)
parser.add_argument("--robot", default="aloha")
parser.add_argument("--kind", choices=["bam", "brm"], default="bam")
parser.add_argument("--demos", type=int, default=5)
parser.add_argument("--components", type=int, default=5)
parser.add_argument("--out", type=Path, required=True)
args = parser.parse_args()

episodes = load_training_episodes(args.data, robot=args.robot, kind=args.kind)[: args.demos]
times = [np.arange(len(e)) / 10.0 for e in episodes]
model = SPDGMM(args.components).fit(np.concatenate(times), np.concatenate([e.bme for e in episodes]))
model.metadata = {
    "robot": args.robot,
    "kind": args.kind,
    "time_unit": "s",
    "episodes": [str(e.path) for e in episodes],
}
model.save(args.out)
scores = [
    float(mra(torch.from_numpy(e.bme), model.regress(t)[0])) for e, t in zip(episodes, times, strict=True)
]
print(
    f"profile of {len(episodes)} demonstrations -> {args.out}; MRA " + ", ".join(f"{s:.3f}" for s in scores)
)
