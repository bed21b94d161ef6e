"""Latency of one action chunk, unguided (DP) and manipulability-guided (ManiDP), per guidance variant.

    python benchmarks/guidance_latency.py [--json] [--preset cpu] [--kind bam|brm] [--batch 1]
                                          [--repeats 40]

All sample (batch, 16, 14) chunks with 10 DDIM steps from the same (untrained) network; a guided one
adds, per guided step, G_B and its gradient for the batch's configurations through the ALOHA
kinematics (BAM or BRM against an SPD-GMR profile prepared once per chunk; the compiled
`CostKernel`). Variants: the paper's ("mean", the reference), "eps", "tweedie" (G_B on x0_hat),
the window of the last 3 steps for mean and tweedie, and the torque-aware objective "torque_bme"
(against a profile of the torque-weighted BAM) for mean and tweedie. Median times over interleaved
rounds (unguided, then every variant, at equal batch), CPU; the ratio is guided / unguided.
Also printed: each variant's weight of the gradient per denoising step in x_t (lambda = 1),
Sigma_t for mean, sqrt(abar_prev) for tweedie.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from manidp.data.normalizer import MinMaxNormalizer
from manidp.policies.diffusion import DiffusionConfig, DiffusionPolicy
from manidp.policies.guidance import GuidanceConfig, ManipulabilityGuidance
from manidp.policies.manidp import fit_guidance_profile
from manidp.robot import DualArm

VARIANTS: dict[str, dict] = {
    "mean (paper)": {"variant": "mean"},
    "eps": {"variant": "eps"},
    "tweedie": {"variant": "tweedie"},
    "mean window=3": {"variant": "mean", "window": 3},
    "tweedie window=3": {"variant": "tweedie", "window": 3},
    "mean torque_bme": {"variant": "mean", "objective": "torque_bme"},
    "tweedie torque_bme": {"variant": "tweedie", "objective": "torque_bme"},
}


def step_weights(scheduler, n_steps: int) -> dict[str, list[float]]:
    """Per DDIM step (first to last), the gradient's weight in x_t at lambda = 1: mean Sigma_t,
    tweedie sqrt(abar_prev)."""
    scheduler.set_timesteps(n_steps)
    abar = scheduler.alphas_cumprod.double()
    stride = scheduler.config.num_train_timesteps // n_steps
    mean, tweedie = [], []
    for t in scheduler.timesteps.tolist():
        a_t = float(abar[t])
        a_prev = float(abar[t - stride]) if t - stride >= 0 else float(scheduler.final_alpha_cumprod)
        mean.append((1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev))
        tweedie.append(a_prev**0.5)
    return {"mean": mean, "tweedie": tweedie}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--kind", choices=("bam", "brm"), default="bam", help="ellipsoid (default bam)")
    parser.add_argument("--batch", type=int, default=1, help="chunks sampled at once (default 1)")
    parser.add_argument("--repeats", type=int, default=40, help="interleaved rounds timed (default 40)")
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
    times = np.arange(60) * 0.1
    profiles = {
        objective: fit_guidance_profile([times], [q], "aloha", args.kind, objective)
        for objective in ("bme", "torque_bme")
    }
    b = args.batch
    obs = {
        "obs/qpos": torch.as_tensor(q[None, :2], dtype=torch.float32).expand(b, -1, -1).contiguous(),
        "obs/bme_log": torch.zeros(b, 2, 6),
        "obs/object_state": torch.zeros(b, 2, 0),
    }

    def guided_run(settings: dict):
        guidance = ManipulabilityGuidance(
            arm,
            profiles[settings.get("objective", "bme")],
            norms["action"],
            GuidanceConfig(scale=1.0, kind=args.kind, **settings),
            config.horizon,
            config.n_obs_steps,
        )
        hook = guidance.step_hook(policy.sample_scheduler)

        def run() -> None:
            guidance.prepare(episode_step=10)
            policy.sample_normalized(obs, torch.Generator().manual_seed(0), step_hook=hook)

        return run

    def unguided() -> None:
        policy.sample_normalized(obs, torch.Generator().manual_seed(0))

    runs = {"unguided": unguided, **{name: guided_run(s) for name, s in VARIANTS.items()}}
    for _ in range(3):  # warm-up (and the kernels' first compilation)
        for fn in runs.values():
            fn()
    samples: dict[str, list[float]] = {name: [] for name in runs}
    # interleaved rounds, so that drifts of this shared machine hit every variant alike
    for _ in range(args.repeats):
        for name, fn in runs.items():
            start = time.perf_counter()
            fn()
            samples[name].append(time.perf_counter() - start)
    times_ms = {name: 1e3 * statistics.median(values) for name, values in samples.items()}
    weights = step_weights(policy.sample_scheduler, config.num_inference_steps)
    report = {
        "unguided_ms": times_ms["unguided"],
        "variants": {
            name: {"guided_ms": times_ms[name], "ratio": times_ms[name] / times_ms["unguided"]}
            for name in VARIANTS
        },
        "step_weights": weights,
        "preset": args.preset,
        "kind": args.kind,
        "batch": b,
        "repeats": args.repeats,
        "torch_threads": torch.get_num_threads(),
    }
    if args.json:
        print(json.dumps(report))
        return
    print(
        f"preset {args.preset}, {args.kind}, batch {b}, {config.num_inference_steps} DDIM steps, "
        f"torch threads {report['torch_threads']}, CPU, median of {args.repeats} interleaved rounds"
    )
    print(f"{'unguided':20s} {times_ms['unguided']:8.1f} ms")
    for name, row in report["variants"].items():
        print(f"{name:20s} {row['guided_ms']:8.1f} ms   ratio {row['ratio']:.3f}")
    for name, w in weights.items():
        print(f"step weights {name:8s} " + " ".join(f"{v:.3f}" for v in w) + f"   sum {sum(w):.2f}")


if __name__ == "__main__":
    main()
