"""Diffusion policy (Chi et al.): 1-D conditional UNet, DDPM training, DDIM sampling."""

from manidp.policies.diffusion.config import PRESETS, DiffusionConfig
from manidp.policies.diffusion.policy import DiffusionPolicy
from manidp.policies.diffusion.unet import ConditionalUnet1D

__all__ = ["PRESETS", "ConditionalUnet1D", "DiffusionConfig", "DiffusionPolicy"]
