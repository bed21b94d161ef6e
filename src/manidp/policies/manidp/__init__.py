"""ManiDP: diffusion policy + manipulability-guided sampling."""

from manidp.policies.manidp.policy import ManiDPPolicy
from manidp.policies.manidp.profile import fit_guidance_profile

__all__ = ["ManiDPPolicy", "fit_guidance_profile"]
