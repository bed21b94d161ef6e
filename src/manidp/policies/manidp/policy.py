"""ManiDP: the diffusion policy sampled with manipulability guidance (paper, Algorithm 1).

Training is the diffusion policy's own; ManiDP adds, at sampling time, the gradient of G_B (the
squared distance of the chunk's bimanual ellipsoids to the expert SPD-GMR profile) to each
denoising step. A ManiDP folder is a diffusion policy folder plus the profile and the guidance:

    config.json        type "manidp.manidp", the diffusion config and normalisers, the robot name,
                       the representation (bam | brm) and the guidance settings (GuidanceConfig:
                       scale, variant, clip, clip_value, kind, dt, window, objective; a config saved
                       before window / objective existed loads with the paper's defaults)
    model.safetensors  the diffusion weights (the same tensors as the DP it was made from)
    profile.json       the SPD-GMR profile of the expert BMEs over time in seconds (SPDGMM.save)

`guidance_enabled = False` samples exactly like DP from the same weights ("dp" in reports).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from manidp.errors import FileFormatError, InvalidInputError
from manidp.learning.spd_gmm import SPDGMM
from manidp.policies.diffusion.config import DiffusionConfig
from manidp.policies.diffusion.policy import DiffusionPolicy, read_policy_metadata
from manidp.policies.guidance import GuidanceConfig, ManipulabilityGuidance
from manidp.robot.dual_arm import DualArm

PROFILE_FILE = "profile.json"


class ManiDPPolicy(DiffusionPolicy):
    """DiffusionPolicy whose chunks are sampled with `ManipulabilityGuidance` against `profile`."""

    policy_type = "manidp.manidp"

    def __init__(
        self,
        config: DiffusionConfig,
        normalizers: dict,
        profile: SPDGMM,
        robot: str,
        guidance: GuidanceConfig,
        guidance_enabled: bool = True,
    ) -> None:
        # a profile without "objective" in its metadata is of the plain BMEs (the paper's)
        theirs_objective = profile.metadata.get("objective", "bme")
        for key, ours, theirs in (
            ("kind", guidance.kind, profile.metadata.get("kind")),
            ("robot", robot, profile.metadata.get("robot")),
            ("objective", guidance.objective, theirs_objective),
        ):
            if theirs is not None and theirs != ours:
                raise InvalidInputError(
                    f"the profile was fitted for {key} {theirs!r}, the guidance uses {ours!r}"
                    + (
                        " (fit one with manidp.policies.manidp.fit_guidance_profile)"
                        if key == "objective"
                        else ""
                    )
                )
        super().__init__(config, normalizers)
        self.profile, self.robot, self.guidance_config = profile, robot, guidance
        self.guidance_enabled = guidance_enabled
        self.guidance = ManipulabilityGuidance(
            DualArm.named(robot), profile, normalizers["action"], guidance, config.horizon, config.n_obs_steps
        )
        self._hook = self.guidance.step_hook(self.sample_scheduler)

    @property
    def name(self) -> str:  # type: ignore[override]
        return "manidp" if self.guidance_enabled else "dp"

    @classmethod
    def from_diffusion(
        cls, policy: DiffusionPolicy, profile: SPDGMM, robot: str, guidance: GuidanceConfig
    ) -> ManiDPPolicy:
        """Wrap a trained diffusion policy (its weights are shared, not copied)."""
        out = cls(policy.config, policy.normalizers, profile, robot, guidance)
        out.model = policy.model
        return out

    def with_guidance(self, enabled: bool | None = None, **changes: Any) -> ManiDPPolicy:
        """The same weights and profile with other guidance settings (e.g. scale=0.5,
        variant="tweedie", window=3): any `GuidanceConfig` field; the objective must match the
        profile's."""
        out = ManiDPPolicy(
            self.config,
            self.normalizers,
            self.profile,
            self.robot,
            replace(self.guidance_config, **changes),
            self.guidance_enabled if enabled is None else enabled,
        )
        out.model = self.model
        return out

    def predict_action_chunk(
        self,
        obs: dict[str, torch.Tensor],
        generator: torch.Generator | None = None,
        episode_step: int | None = None,
    ) -> torch.Tensor:
        """Un-normalised guided chunk (B, horizon, 14); `episode_step` (control steps since the
        episode start, of the newest observation) sets the profile's phase, 0 if not given."""
        if not self.guidance_enabled:
            return super().predict_action_chunk(obs, generator)
        self.guidance.prepare(0 if episode_step is None else episode_step)
        x = self.sample_normalized(obs, generator, step_hook=self._hook)
        return self.normalizers["action"].unnormalize(x)

    # ----------------------------------------------------------- persistence
    def _metadata(self) -> dict[str, Any]:
        return {
            **super()._metadata(),
            "robot": self.robot,
            "guidance": self.guidance_config.to_dict(),
            "guidance_enabled": self.guidance_enabled,
        }

    def save_pretrained(self, folder: str | Path) -> Path:
        folder = super().save_pretrained(folder)
        self.profile.save(folder / PROFILE_FILE)
        return folder

    @classmethod
    def from_pretrained(cls, folder: str | Path) -> ManiDPPolicy:
        folder = Path(folder)
        meta = read_policy_metadata(folder, expected=cls.policy_type)
        if not (folder / PROFILE_FILE).exists():
            raise FileFormatError(f"{folder} has no {PROFILE_FILE}; a ManiDP folder needs its profile")
        for key in ("robot", "guidance"):
            if key not in meta:
                raise FileFormatError(f"{folder / 'config.json'} lacks {key!r} (a ManiDP folder has it)")
        try:
            guidance = GuidanceConfig.from_dict(meta["guidance"])
        except InvalidInputError as err:
            raise FileFormatError(f"{folder / 'config.json'} holds bad guidance settings: {err}") from err
        return cls._build(
            folder,
            meta,
            profile=SPDGMM.load(folder / PROFILE_FILE),
            robot=meta["robot"],
            guidance=guidance,
            guidance_enabled=bool(meta.get("guidance_enabled", True)),
        )
