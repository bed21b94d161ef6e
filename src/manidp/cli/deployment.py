"""`serve`: a policy for a robot's control loop, behind the safety limits."""

from __future__ import annotations

import argparse
from pathlib import Path

from manidp.cli.args import (
    ROBOTS,
    nonnegative_float,
    positive_float,
)
from manidp.errors import InvalidInputError


def tcp_port(text: str) -> int:
    """A TCP port, 1..65535, or 0 (pick a free one); anything else is refused at parse time (a
    larger number would be wrapped by the socket layer to another port than the one printed)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a TCP port 1..65535 (0: a free one), got {text!r}"
        ) from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a TCP port 1..65535 (0: a free one), got {text!r}")
    return value


def _cmd_serve(args: argparse.Namespace) -> int:
    import logging

    from manidp.deploy.server import PolicyServer, ServerConfig
    from manidp.policies.loading import load_policy
    from manidp.policies.safety import SafetyLimits
    from manidp.robot.dual_arm import DualArm

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    config = ServerConfig(
        host=args.host, port=args.port, seed=args.seed, max_message_bytes=int(args.max_message_mb * 2**20)
    )
    config.check()  # before the policy is loaded
    policy = load_policy(args.policy)
    robot = config.robot = args.robot or getattr(policy, "robot", None)
    if robot is None:
        raise InvalidInputError("--robot is needed for the safety limits (the policy folder names none)")
    limits = SafetyLimits.for_robot(robot, max_step=None if args.max_step == 0 else args.max_step)
    server = PolicyServer(policy, limits, config)
    seconds = server.warm_up(DualArm.named(robot).home.numpy())
    print(
        f"serving {policy.name} from {args.policy} on tcp://{args.host}:{server.port} (robot {robot}, "
        f"max step {limits.max_step} rad; warm-up {seconds:.1f} s); Ctrl-C stops",
        flush=True,
    )
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        server.stop()
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this group's commands to the `manidp` parser."""
    p = sub.add_parser(
        "serve",
        help="serve a policy to a robot's control loop (ZeroMQ + msgpack; manidp.client.PolicyClient)",
        description="One client at a time; every action passes the robot's joint limits, a maximum "
        "joint step per control period and NaN rejection, and the reply says which applied.",
    )
    p.add_argument("--policy", type=Path, required=True, help="policy folder (DP, ManiDP, ACT or GMR)")
    p.add_argument(
        "--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)"
    )
    p.add_argument(
        "--port", type=tcp_port, default=8765, help="TCP port 1..65535 (default 8765; 0 picks a free one)"
    )
    p.add_argument(
        "--robot", choices=ROBOTS, default=None, help="robot of the safety limits (default: the policy's)"
    )
    p.add_argument(
        "--max-step",
        type=nonnegative_float,
        default=0.17,
        help="largest arm joint change per control period, rad (default 0.17; 0 turns it off)",
    )
    p.add_argument("--seed", type=int, default=0, help="sampling seed of each episode (default 0)")
    p.add_argument(
        "--max-message-mb",
        type=positive_float,
        default=32.0,
        help="largest request in MiB, dropped on arrival beyond it (default 32: four full-HD frames fit)",
    )
    p.set_defaults(func=_cmd_serve)
