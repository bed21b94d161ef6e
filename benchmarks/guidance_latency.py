"""Latency of one action chunk, unguided (DP) and manipulability-guided (ManiDP), CPU preset.

    python benchmarks/guidance_latency.py [--json] [--preset cpu] [--kind bam|brm] [--repeats 40]

Both sample a (16, 14) chunk with 10 DDIM steps at batch 1 from the same (untrained) network; the
guided one adds, per step, G_B and its gradient for the 16 configurations through the ALOHA
kinematics (BAM or BRM against an SPD-GMR profile prepared once per chunk; the compiled
`CostKernel`). Median times over interleaved pairs of runs, CPU.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from manidp.data.normalizer import MinMaxNormalizer
from manidp.learning import SPDGMM
from manidp.policies.diffusion import DiffusionConfig, DiffusionPolicy
from manidp.policies.guidance import GuidanceConfig, ManipulabilityGuidance
from manidp.robot import DualArm


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--kind", choices=("bam", "brm"), default="bam", help="ellipsoid (default bam)")
    parser.add_argument("--repeats", type=int, default=40, help="interleaved pairs timed (default 40)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.manual_seed(0)
    arm = DualArm.aloha()
    home = arm.home.numpy()
    span = np.concatenate([np.full(6, 0.5), [0.5], np.full(6, 0.5), [0.5]])
    norms = {
        "action": MinMaxNormalizer(home - span, home + span),
        "qpos": MinMaxNormalizer(home - span, home + span),
        "bme_log": MinMaxNormalizer(np.full(6, -5.0), np.full(6, 1.0)),
    }
    config = DiffusionConfig.preset(args.preset, obs_dims={"qpos": 14, "bme_log": 6, "object_state": 0})
    policy = DiffusionPolicy(config, norms).eval()
    rng = np.random.default_rng(0)
    q = home + rng.normal(0, 0.2, size=(60, 14))
    ellipsoids = arm.bam(torch.from_numpy(q)) if args.kind == "bam" else arm.brm(torch.from_numpy(q))
    profile = SPDGMM(5).fit(np.arange(60) * 0.1, ellipsoids.numpy())
    guidance = ManipulabilityGuidance(
        arm,
        profile,
        norms["action"],
        GuidanceConfig(scale=1.0, kind=args.kind),
        config.horizon,
        config.n_obs_steps,
    )
    obs = {
        "obs/qpos": torch.as_tensor(q[None, :2], dtype=torch.float32),
        "obs/bme_log": torch.zeros(1, 2, 6),
        "obs/object_state": torch.zeros(1, 2, 0),
    }
    hook = guidance.step_hook(policy.sample_scheduler)

    def unguided() -> None:
        policy.sample_normalized(obs, torch.Generator().manual_seed(0))

    def guided() -> None:
        guidance.prepare(episode_step=10)
        policy.sample_normalized(obs, torch.Generator().manual_seed(0), step_hook=hook)

    # interleaved (unguided, guided) pairs, so that drifts of this shared machine hit both alike
    for _ in range(3):
        unguided()
        guided()
    samples: dict[str, list[float]] = {"unguided": [], "guided": []}
    for _ in range(args.repeats):
        for name, fn in (("unguided", unguided), ("guided", guided)):
            start = time.perf_counter()
            fn()
            samples[name].append(time.perf_counter() - start)
    times = {name: 1e3 * statistics.median(values) for name, values in samples.items()}
    report = {
        "unguided_ms": times["unguided"],
        "guided_ms": times["guided"],
        "ratio": times["guided"] / times["unguided"],
        "preset": args.preset,
        "kind": args.kind,
        "torch_threads": torch.get_num_threads(),
    }
    if args.json:
        print(json.dumps(report))
        return
    print(
        f"preset {args.preset}, {args.kind}, batch 1, 10 DDIM steps, "
        f"torch threads {report['torch_threads']}, CPU"
    )
    print(
        f"unguided {report['unguided_ms']:.1f} ms   guided {report['guided_ms']:.1f} ms   "
        f"ratio {report['ratio']:.3f}"
    )


if __name__ == "__main__":
    main()
