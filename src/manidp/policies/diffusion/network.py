"""The noise-prediction network: the 1-D conditional UNet and, when the policy sees cameras, their
encoders, in one module (one optimiser, one DDP wrapper and one safetensors file for both).

Without cameras its weights are exactly the UNet's (same names); camera encoder weights live
under `obs_encoder.`.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

from manidp.policies.diffusion.config import DiffusionConfig
from manidp.policies.diffusion.unet import ConditionalUnet1D
from manidp.policies.diffusion.vision import CameraEncoder


class NoisePredictor(ConditionalUnet1D):
    """eps(x_t, t, observation): x (B, horizon, action_dim), t (1,) or (B,), state condition
    (B, n_obs * state_dim), images camera -> (B, n_obs, H, W, 3) uint8 (or None without cameras)."""

    def __init__(self, config: DiffusionConfig) -> None:
        super().__init__(
            config.action_dim,
            config.obs_feature_dim,
            config.down_dims,
            config.kernel_size,
            config.n_groups,
            config.step_embed_dim,
        )
        self.obs_encoder = (
            CameraEncoder(
                config.cameras,
                image_size=config.image_size,
                crop_fraction=config.crop_fraction,
                resize=config.image_resize,
                num_keypoints=config.vision_keypoints,
                width=config.vision_width,
                feature_dim=config.vision_feature_dim,
            )
            if config.cameras
            else None
        )

    def condition(
        self,
        state: torch.Tensor,
        images: Mapping[str, torch.Tensor] | None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """The full condition (B, obs_feature_dim): state features, then camera features per step."""
        if self.obs_encoder is None:
            return state
        if images is None:
            raise ValueError(f"this policy needs camera images {list(self.obs_encoder.cameras)}")
        return torch.cat([state, self.obs_encoder(images, generator).flatten(1)], dim=-1)

    def forward(  # type: ignore[override]
        self,
        x: torch.Tensor,
        timesteps: torch.Tensor,
        cond: torch.Tensor,
        images: Mapping[str, torch.Tensor] | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """With `images`, `cond` is the state condition and the cameras are encoded here (training);
        without, `cond` is a full condition from `condition` (sampling encodes once per chunk)."""
        if images is not None:
            cond = self.condition(cond, images, generator)
        return super().forward(x, timesteps, cond)
