"""Serve a trained policy and drive it from a robot-side client, as your 10 Hz control loop would.

    python examples/serve_and_act.py --policy DIR [--robot aloha] [--steps 20]

In deployment the two halves run on different processes (or machines on one LAN):
    robot computer:  manidp serve --policy DIR --robot aloha          (binds 127.0.0.1:8765)
    control loop:    client = PolicyClient("127.0.0.1", 8765); client.reset(); client.act(obs)
Here both run in one process (the server in a thread) on a made-up observation stream.
"""

import argparse
from pathlib import Path

import numpy as np

from manidp.client import PolicyClient
from manidp.deploy.server import PolicyServer, ServerConfig
from manidp.policies.loading import load_policy
from manidp.policies.safety import SafetyLimits
from manidp.robot import DualArm

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--policy", type=Path, required=True)
parser.add_argument("--robot", default="aloha")
parser.add_argument("--steps", type=int, default=20)
args = parser.parse_args()

policy = load_policy(args.policy)
server = PolicyServer(policy, SafetyLimits.for_robot(args.robot), ServerConfig(port=0, robot=args.robot))
server.warm_up(DualArm.named(args.robot).home.numpy())
thread = server.start()
n_obj = int(getattr(policy.config, "obs_dims", {}).get("object_state", 0))
qpos = DualArm.named(args.robot).home.numpy()
limited = 0
with PolicyClient("127.0.0.1", server.port) as client:
    client.reset(seed=0)
    for _ in range(args.steps):
        action = client.act({"qpos": qpos, "object_state": np.zeros(n_obj)})
        limited += client.last_reply["safety"]["applied"]
        qpos = action  # a perfect robot reaches each target by the next step
server.stop()
thread.join(5)
print(f"{args.steps} actions from {policy.name} over localhost; a safety limit acted on {limited} of them")
