"""Request latency of `manidp serve` on this machine: DP and ManiDP (CPU preset, untrained weights:
latency does not depend on them), client and server on localhost in one process pair.

    python benchmarks/serve_latency.py [--requests 80] [--json]

A request either samples a new action chunk (every n_action_steps = 8th request: 10 DDIM steps,
with guidance for ManiDP) or pops the next queued action; both are reported (median and 90th
percentile, ms, round trip as the client sees it, CPU).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from manidp.client import PolicyClient
from manidp.data.normalizer import MinMaxNormalizer
from manidp.deploy.server import PolicyServer, ServerConfig
from manidp.learning import SPDGMM
from manidp.policies.diffusion import DiffusionConfig, DiffusionPolicy
from manidp.policies.guidance import GuidanceConfig
from manidp.policies.manidp import ManiDPPolicy
from manidp.policies.safety import SafetyLimits
from manidp.robot import DualArm


def build(kind: str) -> DiffusionPolicy:
    torch.manual_seed(0)
    arm = DualArm.aloha()
    home = arm.home.numpy()
    span = np.full(14, 0.5)
    norms = {
        "action": MinMaxNormalizer(home - span, home + span),
        "qpos": MinMaxNormalizer(home - span, home + span),
        "bme_log": MinMaxNormalizer(np.full(6, -5.0), np.full(6, 1.0)),
    }
    config = DiffusionConfig.preset("cpu", obs_dims={"qpos": 14, "bme_log": 6, "object_state": 0})
    policy = DiffusionPolicy(config, norms).eval()
    if kind == "dp":
        return policy
    q = home + np.random.default_rng(0).normal(0, 0.2, size=(60, 14))
    profile = SPDGMM(5).fit(np.arange(60) * 0.1, arm.bam(torch.from_numpy(q)).numpy())
    return ManiDPPolicy.from_diffusion(policy, profile, "aloha", GuidanceConfig(kind="bam"))


def measure(kind: str, requests: int) -> dict[str, float]:
    server = PolicyServer(build(kind), SafetyLimits.for_robot("aloha"), ServerConfig(port=0, robot="aloha"))
    home = DualArm.aloha().home.numpy()
    server.warm_up(home)
    thread = server.start()
    chunk, queued = [], []
    try:
        with PolicyClient("127.0.0.1", server.port, timeout_s=60) as client:
            client.reset(seed=0)
            for k in range(requests + 8):
                obs = {"qpos": home + 0.001 * k, "object_state": np.zeros(0)}
                start = time.perf_counter()
                client.act(obs)
                elapsed = 1e3 * (time.perf_counter() - start)
                if k >= 8:  # warm-up: the first chunk compiles the guidance kernel
                    (chunk if k % 8 == 0 else queued).append(elapsed)
    finally:
        server.stop()
        thread.join(5)
    q90 = lambda v: float(np.percentile(v, 90))  # noqa: E731
    return {
        "chunk_median_ms": statistics.median(chunk),
        "chunk_p90_ms": q90(chunk),
        "queued_median_ms": statistics.median(queued),
        "queued_p90_ms": q90(queued),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--requests", type=int, default=80)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    report = {kind: measure(kind, args.requests) for kind in ("dp", "manidp")}
    report["torch_threads"] = torch.get_num_threads()
    if args.json:
        print(json.dumps(report))
        return
    print(f"manidp serve round trip on localhost, CPU preset, torch threads {report['torch_threads']}, CPU")
    for kind in ("dp", "manidp"):
        r = report[kind]
        print(
            f"{kind:7s} new chunk {r['chunk_median_ms']:.1f} ms (p90 {r['chunk_p90_ms']:.1f})   "
            f"queued action {r['queued_median_ms']:.2f} ms (p90 {r['queued_p90_ms']:.2f})"
        )


if __name__ == "__main__":
    main()
