"""Analyse the bimanual manipulability of one recorded episode of your robot.

    python examples/analyze_real_episode.py --data DATA [--episode 0] [--robot aloha] [--kind bam] --out DIR

DATA is a folder of ALOHA / X-Trainer HDF5 episodes (or this package's), one such file, or a LeRobot
dataset (v2.1 / v3.0): the format is detected. The episode is brought to the policy rate (10 Hz) and
its BAM (symmetric tasks) or BRM (asymmetric ones) computed per step on the named robot; DIR gets
bme.csv, analysis.json, ellipsoids.png and eigenvalues.png.
"""

import argparse
from pathlib import Path

from manidp.data.formats import load_recorded
from manidp.eval.episode_analysis import AnalysisConfig, analyze_trajectory

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--data", type=Path, required=True)
parser.add_argument("--episode", type=int, default=0, help="which episode of DATA (default the first)")
parser.add_argument("--robot", default="aloha", help="aloha or nova2_xtrainer (default aloha)")
parser.add_argument("--kind", choices=["bam", "brm"], default="bam")
parser.add_argument("--out", type=Path, required=True)
args = parser.parse_args()

episodes = load_recorded(args.data)
episode = episodes[args.episode].downsample(10.0)
summary = analyze_trajectory(
    episode.qpos, episode.fps, args.out, AnalysisConfig(robot=args.robot, kind=args.kind), episode.source
)
print(
    f"{summary['steps']} steps at {summary['fps']:g} Hz; condition number "
    f"{summary['condition_min']:.1f}-{summary['condition_max']:.1f}; mean TCI {summary['tci_mean']:.3f}; "
    f"pictures in {args.out}"
)
