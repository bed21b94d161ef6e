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

Beyond the paper (issue 20; "mean" stays the reference and default):

    variant "tweedie": G_B is evaluated on the network's clean-sample estimate (Tweedie's formula)
        x0_hat = clip((x_t - sqrt(1 - abar_t) eps_hat) / sqrt(abar_t)), with the step's eps_hat
        held constant (not differentiated through the UNet), and the step is taken there and
        re-noised with the same eps_hat:

            x_prev = sqrt(abar_prev) (x0_hat + lambda g0) + sqrt(1 - abar_prev) eps_hat
                   = x_prev_DDIM + lambda sqrt(abar_prev) g0,      g0 = -grad_x0 G_B(x0_hat).

        With eps_hat constant, grad_{x_t} G_B(x0_hat(x_t)) = grad_x0 G_B / sqrt(abar_t), so the push
        is along the gradient in x_t through x0_hat, of size lambda sqrt(abar_prev abar_t) times it.
        lambda is the step on the clean estimate per denoising step (normalised action units per
        unit of g0), and its weight in x_t grows with the signal: sqrt(abar_prev) is small on the
        early, noisy steps and 1 on the last (which the "mean" variant cannot guide: Sigma = 0
        there). Why eps_hat is constant: differentiating through the network would add a UNet
        backward pass (about twice its forward) per step, i.e. a guided/unguided latency ratio
        near 3 on CPU instead of the target <= 1.15; g0 is the same compiled kinematic gradient as
        the other variants'.
    window k: guide only the last k of the denoising steps (None: all steps, the paper's; k >= the
        number of steps is all steps too). The early steps carry most of lambda Sigma while the
        sample is still mostly noise.
    objective "torque_bme": B weighted by the inverse joint torque limits, B_T = tau_bar^2 J T^-2 J^T (see
        `manidp.manipulability.objective`), against a profile of the same quantity
        (`manidp.policies.manidp.profile.fit_guidance_profile`); "bme" (default) is the paper's.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import torch

from manidp.data.normalizer import MinMaxNormalizer
from manidp.errors import InvalidInputError
from manidp.learning.spd_gmm import SPDGMM
from manidp.manipulability.cost import manipulability_cost
from manidp.manipulability.cost_kernel import CostKernel
from manidp.manipulability.objective import OBJECTIVES, objective_weights
from manidp.robot.dual_arm import DualArm
from manidp.spd.riemann import DistanceReference

VARIANTS = ("mean", "eps", "tweedie")
"""mean: the paper's (Algorithm 1, the reference); eps: Dhariwal & Nichol's DDIM form; tweedie: on x0_hat."""
CLIPS = ("value", "norm", None)


@dataclass
class GuidanceConfig:
    """Guided sampling's settings. The default scale 0.5 did best on both end-to-end benchmarks
    at the CPU preset (box lifting and plate wiping, 50 episodes each: see the README); 2 and more
    over-steer the early, high-variance steps.

    Fields: scale lambda (>= 0; 0 samples exactly like DP); variant "mean" (the paper's) | "eps" |
    "tweedie"; clip "value" | "norm" | None with clip_value (> 0); kind "bam" | "brm"; dt the
    control period (s); window None (all denoising steps) or k >= 1 (the last k); objective "bme"
    (the paper's) | "torque_bme". A saved config without window / objective loads with these
    defaults (the paper's sampling). The default scale was chosen for "mean"; lambda's per-step
    weight in x_t differs by variant (over the 10 DDIM steps of the squared-cosine schedule: Sigma_t
    sums to 2.17, 72 % of it in the first three steps; tweedie's sqrt(abar_prev) sums to 7.59,
    rising from 0.29 to 1), so choose lambda per variant on validation seeds. With an exact
    Gaussian denoiser on synthetic demonstrations (benchmarks/guidance_push.py, 20 seeds) tweedie at
    lambda 0.1 lowered G_B from 13.3 to 2.3 (mean at lambda 1: 5.2) and overshot at lambda 1 (25.7):
    its useful lambda is about ten times smaller; mean with a window of the last 3 steps barely
    guides (Sigma_t <= 0.024 there)."""

    scale: float = 0.5
    variant: str = "mean"
    clip: str | None = "value"
    clip_value: float = 1.0
    kind: str = "bam"
    dt: float = 0.1
    window: int | None = None
    objective: str = "bme"

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise InvalidInputError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.clip not in CLIPS:
            raise InvalidInputError(f"clip must be one of {CLIPS}, got {self.clip!r}")
        if self.kind not in ("bam", "brm"):
            raise InvalidInputError(f"kind must be 'bam' or 'brm', got {self.kind!r}")
        if self.objective not in OBJECTIVES:
            raise InvalidInputError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if self.window is not None and (
            isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1
        ):
            raise InvalidInputError(
                f"window must be None (all denoising steps) or an integer >= 1 (the last k steps), "
                f"got {self.window!r}"
            )
        for name, low in (("scale", 0.0), ("clip_value", None), ("dt", None)):
            value = getattr(self, name)
            ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
            if not ok or (value < low if low is not None else value <= 0):
                expected = ">= 0" if low is not None else "> 0"
                raise InvalidInputError(f"{name} must be a finite number {expected}, got {value!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GuidanceConfig:
        """From `to_dict`'s output (a policy's config.json); missing fields take the defaults."""
        if not isinstance(data, dict):
            raise InvalidInputError(f"guidance settings must be a JSON object, got {type(data).__name__}")
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise InvalidInputError(
                f"unknown guidance settings {unknown}; expected some of {[f.name for f in fields(cls)]}"
            )
        return cls(**data)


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
        self._w = objective_weights(arm, config.objective)  # None or "inverse_torque_limits"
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
        self._kernel = CostKernel(arm, config.kind, w=self._w, layout=(arm_index.numpy(), inv_scale, bias))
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
        return manipulability_cost(self.arm, q, self.reference, kind=self.config.kind, w=self._w).sum(-1)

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
        """The hook for `DiffusionPolicy.sample_normalized(..., step_hook=...)` using `scheduler` (DDIM).

        hook(x_prev, x_t, t, eps) -> the guided x_prev (B, horizon, 14), normalised actions; it
        returns x_prev itself (the same tensor) when lambda = 0 or step t lies outside the window.
        """
        abar = scheduler.alphas_cumprod.double()
        coefficients: dict[tuple[int, int], _StepCoefficients] = {}

        def step_coefficients(t: int) -> _StepCoefficients:
            """The step pair's coefficients and the step's index in the sampling, cached per timestep."""
            n_steps = scheduler.num_inference_steps  # set by sampling (set_timesteps)
            stride = scheduler.config.num_train_timesteps // n_steps
            key = (t, stride)
            if key not in coefficients:
                a_t = float(abar[t])
                a_prev = float(abar[t - stride]) if t - stride >= 0 else float(scheduler.final_alpha_cumprod)
                sigma = (1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev)
                where = (scheduler.timesteps == t).nonzero()
                if len(where) != 1:
                    raise InvalidInputError(f"timestep {t} is not one of {scheduler.timesteps.tolist()}")
                remaining = n_steps - int(where[0, 0])  # steps left including this one: n_steps .. 1
                roots = (a_t**0.5, (1 - a_t) ** 0.5, a_prev**0.5)
                coefficients[key] = _StepCoefficients(sigma, *roots, remaining)
            return coefficients[key]

        clip_range = float(scheduler.config.clip_sample_range) if scheduler.config.clip_sample else None

        def hook(x_prev: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
            t = int(t)
            c = step_coefficients(t)
            lam = self.config.scale
            window = self.config.window
            if lam == 0.0 or (window is not None and c.remaining > window):
                return x_prev
            if self.config.variant == "mean":
                if lam * c.sigma == 0.0:  # the last step's posterior variance is 0: nothing to add
                    return x_prev
                return x_prev + (lam * c.sigma) * self.gradient(x_prev)
            x0 = (x_t - c.sqrt_1ma * eps) / c.sqrt_a
            if self.config.variant == "eps":
                shifted = eps - (c.sqrt_1ma * lam) * self.gradient(x0.clamp(-1, 1))
                return scheduler.step(shifted, t, x_t).prev_sample
            # tweedie: the step on the clean estimate (as the scheduler clips it), re-noised with eps
            if clip_range is not None:
                x0 = x0.clamp(-clip_range, clip_range)
            return x_prev + (lam * c.sqrt_a_prev) * self.gradient(x0)

        return hook


@dataclass(frozen=True)
class _StepCoefficients:
    """One DDIM step pair t -> t_prev: the DDPM posterior variance Sigma, sqrt(abar_t),
    sqrt(1 - abar_t), sqrt(abar_prev), and how many steps remain including this one."""

    sigma: float
    sqrt_a: float
    sqrt_1ma: float
    sqrt_a_prev: float
    remaining: int
