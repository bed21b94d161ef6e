"""Manipulability-guided sampling (ManiDP, Algorithm 1 of the paper).

At each denoising step t -> t_prev the objective G_B(A) = sum_k d^2(B(q_k), B_hat(t_k)) is
evaluated on the step's mean A = mu (the deterministic DDIM update, i.e. the previous sample before
noise), through the action un-normaliser and the robot's kinematics only (not the UNet); with
g = grad_A log p = -grad_A G_B the guided mean is

    variant "mean":  mu + lambda * Sigma * g, Sigma = the DDPM posterior variance of the same step
                     pair, (1 - abar_prev) / (1 - abar_t) * (1 - abar_t / abar_prev) (DDIM's own
                     variance is 0 for eta = 0);
    variant "eps":   the DDIM step recomputed with eps - sqrt(1 - abar_t) * lambda * g, g taken at
                     the step's predicted clean sample (Dhariwal & Nichol's form for DDIM).

g is clipped by value (the authors' implementation) or by norm before scaling. q_k are the arm
joints of the un-normalised action k; B is BAM or BRM; B_hat(t_k) is the SPD-GMR profile at the
time of step k: t_k = (episode_step - n_obs_steps + 1 + k) * dt seconds, clamped to the profile's
time range (the phase of the step along the demonstrations).

The profile should describe what is guided: the BMEs of the demonstrations' actions (servo
setpoints, offset from the measured joints by Kp^-1 J^T f where a task pushes), as
`manidp.data.expert_profile.load_profile_demos` fits by default (source "actions"); a profile of
the measured joints is offset from them by d^2 of about 0.018 per step on box lifting and 0.026
on plate wiping (benchmarks/guidance_target_demos.py).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from manidp.data.normalizer import MinMaxNormalizer
from manidp.learning.spd_gmm import SPDGMM
from manidp.manipulability.cost import manipulability_cost
from manidp.manipulability.cost_kernel import CostKernel
from manidp.robot.dual_arm import DualArm
from manidp.spd.riemann import DistanceReference

VARIANTS = ("mean", "eps")
CLIPS = ("value", "norm", None)


@dataclass
class GuidanceConfig:
    """Guided sampling's settings. The default scale 0.5 did best on both end-to-end benchmarks
    at the CPU preset (box lifting and plate wiping, 50 episodes each: see the README); 2 and more
    over-steer the early, high-variance steps."""

    scale: float = 0.5
    variant: str = "mean"
    clip: str | None = "value"
    clip_value: float = 1.0
    kind: str = "bam"
    dt: float = 0.1

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.clip not in CLIPS:
            raise ValueError(f"clip must be one of {CLIPS}, got {self.clip!r}")
        if self.kind not in ("bam", "brm"):
            raise ValueError(f"kind must be 'bam' or 'brm', got {self.kind!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class ManipulabilityGuidance:
    """G_B, its gradient and the per-step hook for `DiffusionPolicy.sample_normalized`."""

    def __init__(
        self,
        arm: DualArm,
        profile: SPDGMM,
        action_normalizer: MinMaxNormalizer,
        config: GuidanceConfig,
        horizon: int,
        n_obs_steps: int,
    ) -> None:
        self.arm, self.profile, self.norm, self.config = arm, profile, action_normalizer, config
        self.horizon, self.n_obs = horizon, n_obs_steps
        mu = profile.time_means_
        sd = profile.covariances_[:, 0, 0].sqrt()
        self.t_range = (float((mu - 2 * sd).min().clamp_min(0.0)), float((mu + 2 * sd).max()))
        # the profile at every control step of its time range, regressed once: a chunk only indexes it
        steps = np.arange(int(np.ceil(self.t_range[1] / config.dt)) + 1)
        self._grid = DistanceReference(
            profile.regress(np.clip(steps * config.dt, *self.t_range))[0], validate=False
        )
        self.reference: DistanceReference | None = None
        scale, offset, constant = action_normalizer._scale_offset(torch.zeros(1, dtype=torch.float64))
        arm_index = arm._arm_index
        if bool(constant[arm_index].any()):
            raise ValueError("the action normaliser has constant arm joints; guidance needs their range")
        # the gradient is compiled (CostKernel) and reads the arm joints straight off the normalised
        # actions y: q = (y - offset) / scale, less the arm's q_offset
        inv_scale = (1.0 / scale[arm_index]).numpy()
        bias = -offset[arm_index].numpy() * inv_scale - arm.q_offset.reshape(-1).numpy()
        self._kernel = CostKernel(arm, config.kind, layout=(arm_index.numpy(), inv_scale, bias))
        self._chol_inv: np.ndarray | None = None

    def prepare(self, episode_step: int) -> None:
        """Targets B_hat(t_k) of the chunk about to be sampled at `episode_step` (control steps)."""
        k = np.arange(self.horizon) + episode_step - self.n_obs + 1
        t = np.clip(k * self.config.dt, *self.t_range)
        idx = np.rint(t / self.config.dt).astype(int).clip(0, len(self._grid.matrix) - 1)
        self.reference = self._grid[torch.as_tensor(idx)]
        self._chol_inv = self.reference.chol_inv.numpy()

    def cost(self, actions_normalized: torch.Tensor) -> torch.Tensor:
        """G_B per sample: (B, horizon, 14) normalised actions -> (B,), differentiable."""
        if self.reference is None:
            raise RuntimeError("call prepare(episode_step) before sampling with guidance")
        q = self.norm.unnormalize(actions_normalized.double())
        return manipulability_cost(self.arm, q, self.reference, kind=self.config.kind).sum(-1)

    def gradient(self, actions_normalized: torch.Tensor) -> torch.Tensor:
        """g = -grad G_B, clipped as configured: (B, horizon, 14), on the input's device and dtype.

        Computed by hand (`CostKernel`: the cost's closed-form gradient, compiled, times the
        un-normaliser's diagonal Jacobian), not by autograd: this runs at every denoising step.
        """
        if self.reference is None or self._chol_inv is None:
            raise RuntimeError("call prepare(episode_step) before sampling with guidance")
        x = actions_normalized.detach()
        y = (x if x.dtype in (torch.float32, torch.float64) else x.float()).cpu().numpy()
        _, g = self._kernel(y, self._chol_inv)  # dG_B/dy, zero for the grippers
        np.negative(g, out=g)
        if self.config.clip == "value":
            np.clip(g, -self.config.clip_value, self.config.clip_value, out=g)
        elif self.config.clip == "norm":
            norm = np.sqrt((g.astype(np.float64) ** 2).sum((-2, -1), keepdims=True)).clip(min=1e-12)
            g *= np.minimum(self.config.clip_value / norm, 1.0).astype(g.dtype)
        return torch.from_numpy(g).to(x.device, x.dtype)

    def step_hook(self, scheduler):
        """The hook for `DiffusionPolicy.sample_normalized(..., step_hook=...)` using `scheduler` (DDIM)."""
        abar = scheduler.alphas_cumprod.double()
        coefficients: dict[tuple[int, int], tuple[float, float, float]] = {}

        def step_coefficients(t: int) -> tuple[float, float, float]:
            """(Sigma of the step pair, sqrt(abar_t), sqrt(1 - abar_t)), cached per timestep."""
            stride = scheduler.config.num_train_timesteps // scheduler.num_inference_steps  # set by sampling
            key = (t, stride)
            if key not in coefficients:
                a_t = float(abar[t])
                a_prev = float(abar[t - stride]) if t - stride >= 0 else float(scheduler.final_alpha_cumprod)
                sigma = (1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev)
                coefficients[key] = (sigma, a_t**0.5, (1 - a_t) ** 0.5)
            return coefficients[key]

        def hook(x_prev: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
            t = int(t)
            sigma, sqrt_a, sqrt_1ma = step_coefficients(t)
            lam = self.config.scale
            if self.config.variant == "mean":
                if lam * sigma == 0.0:  # the last step's posterior variance is 0: nothing to add
                    return x_prev
                return x_prev + (lam * sigma) * self.gradient(x_prev)
            x0 = (x_t - sqrt_1ma * eps) / sqrt_a
            shifted = eps - (sqrt_1ma * lam) * self.gradient(x0.clamp(-1, 1))
            return scheduler.step(shifted, t, x_t).prev_sample

        return hook
