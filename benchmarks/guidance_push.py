"""Where each guidance variant pushes over the denoising steps, with an exact Gaussian denoiser.

    python benchmarks/guidance_push.py [--json] [--scale 1.0] [--seeds 20] [--demos 10]

Synthetic bimanual demonstrations (`synthetic_joint_trajectory` around the ALOHA home posture, not a
simulated task); their (16, 14) chunks, normalised to [-1, 1], define a per-entry Gaussian
N(m, s^2), whose exact noise prediction eps(x_t) = (x_t - sqrt(abar) E[x0 | x_t]) / sqrt(1 - abar),
E[x0 | x_t] = m + sqrt(abar) s^2 / (abar s^2 + 1 - abar) (x_t - sqrt(abar) m), stands in for the
network. The profile is the SPD-GMR of the demonstrations' BAM. For each variant at lambda =
`--scale`, over `--seeds` chunks sampled with 10 DDIM steps: per step, the mean |g| of the
unclipped gradient where it is evaluated (mu for mean, x0_hat for tweedie), the fraction of arm
entries at the clip (|g| >= 1), and the mean |push| added to x_prev; at the end, G_B of the guided
chunk against the unguided one of the same seed and their mean distance (normalised units).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from diffusers import DDIMScheduler

from manidp.data.episodes import synthetic_joint_trajectory
from manidp.data.normalizer import MinMaxNormalizer
from manidp.policies.diffusion import DiffusionConfig
from manidp.policies.guidance import GuidanceConfig, ManipulabilityGuidance
from manidp.policies.manidp import fit_guidance_profile
from manidp.robot import DualArm

VARIANTS: dict[str, dict] = {
    "mean (paper)": {"variant": "mean"},
    "mean window=3": {"variant": "mean", "window": 3},
    "eps": {"variant": "eps"},
    "tweedie": {"variant": "tweedie"},
    "tweedie window=3": {"variant": "tweedie", "window": 3},
}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scale", type=float, default=1.0, help="lambda (default 1)")
    parser.add_argument("--seeds", type=int, default=20, help="chunks sampled (default 20)")
    parser.add_argument("--demos", type=int, default=10, help="synthetic demonstrations (default 10)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    arm = DualArm.aloha()
    demos = [synthetic_joint_trajectory(arm.home.numpy(), steps=60, seed=k) for k in range(args.demos)]
    norm = MinMaxNormalizer.fit(np.concatenate(demos))
    times = [np.arange(len(q)) * 0.1 for q in demos]
    profile = fit_guidance_profile(times, demos, "aloha", "bam")
    config = DiffusionConfig()
    horizon, n_obs, episode_step = config.horizon, config.n_obs_steps, 20
    start = episode_step - n_obs + 1
    chunks = np.stack(
        [norm.normalize(q[start : start + horizon]) for q in demos]
    )  # expert chunks at that phase
    m = torch.as_tensor(chunks.mean(0), dtype=torch.float64)
    var = torch.as_tensor(chunks.var(0), dtype=torch.float64).clamp_min(1e-4)
    scheduler = DDIMScheduler(
        num_train_timesteps=config.num_train_timesteps,
        beta_schedule=config.beta_schedule,
        prediction_type=config.prediction_type,
        clip_sample=config.clip_sample,
    )
    abar = scheduler.alphas_cumprod.double()

    def denoiser(x: torch.Tensor, t: int) -> torch.Tensor:
        a = abar[t]
        x0 = m + a.sqrt() * var / (a * var + 1 - a) * (x - a.sqrt() * m)
        return (x - a.sqrt() * x0) / (1 - a).sqrt()

    def sample(hook=None) -> torch.Tensor:
        x = torch.randn(
            (args.seeds, horizon, 14), generator=torch.Generator().manual_seed(0), dtype=torch.float64
        )
        scheduler.set_timesteps(config.num_inference_steps)
        for t in scheduler.timesteps:
            eps = denoiser(x, int(t))
            x_prev = scheduler.step(eps, t, x).prev_sample
            x = hook(x_prev, x, t, eps) if hook is not None else x_prev
        return x

    def make(settings: dict, clip: str | None = "value") -> ManipulabilityGuidance:
        g = ManipulabilityGuidance(
            arm, profile, norm, GuidanceConfig(scale=args.scale, clip=clip, **settings), horizon, n_obs
        )
        g.prepare(episode_step)
        return g

    plain = sample()
    arm_columns = arm._arm_index
    expert_grad = make({}, clip=None).gradient(torch.as_tensor(chunks))[..., arm_columns].abs().mean()
    report: dict = {"scale": args.scale, "seeds": args.seeds, "expert_chunk_mean_abs_g": float(expert_grad)}
    reference = make({})
    report["unguided_G_B"] = float(reference.cost(plain).mean())
    for name, settings in VARIANTS.items():
        guidance, raw = make(settings), make(settings, clip=None)
        evaluated: list[torch.Tensor] = []
        clipped_gradient = guidance.gradient

        def recording(
            x: torch.Tensor, clipped_gradient=clipped_gradient, evaluated=evaluated
        ) -> torch.Tensor:
            evaluated.append(x)
            return clipped_gradient(x)

        guidance.gradient = recording  # type: ignore[method-assign]
        hook = guidance.step_hook(scheduler)
        rows = []

        def logging_hook(x_prev, x_t, t, eps, hook=hook, rows=rows, evaluated=evaluated, raw=raw):
            n_before = len(evaluated)
            out = hook(x_prev, x_t, t, eps)
            push = float((out - x_prev)[..., arm_columns].abs().mean())
            if len(evaluated) > n_before:
                g = raw.gradient(evaluated[-1])[..., arm_columns].abs()
                rows.append(
                    {
                        "mean_abs_g": float(g.mean()),
                        "clipped": float((g >= 1.0).double().mean()),
                        "push": push,
                    }
                )
            else:
                rows.append({"mean_abs_g": None, "clipped": None, "push": push})
            return out

        guided = sample(logging_hook)
        report[name] = {
            "steps": rows,
            "G_B": float(reference.cost(guided).mean()),
            "distance_to_unguided": float((guided - plain)[..., arm_columns].abs().mean()),
        }
    if args.json:
        print(json.dumps(report))
        return
    print(
        f"exact Gaussian denoiser, synthetic demos, lambda {args.scale}, {args.seeds} seeds, 10 DDIM steps; "
        f"mean |g| on expert chunks {report['expert_chunk_mean_abs_g']:.3f}; "
        f"unguided G_B {report['unguided_G_B']:.3f}"
    )
    for name in VARIANTS:
        r = report[name]
        print(f"{name}: G_B {r['G_B']:.3f}, mean |guided - unguided| {r['distance_to_unguided']:.4f}")
        for key, label in (("mean_abs_g", "|g|    "), ("clipped", "clipped"), ("push", "|push| ")):
            values = ["   -  " if row[key] is None else f"{row[key]:6.3f}" for row in r["steps"]]
            print(f"    {label} " + " ".join(values))


if __name__ == "__main__":
    main()
