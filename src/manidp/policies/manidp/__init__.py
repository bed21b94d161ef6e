"""ManiDP: diffusion policy + manipulability-guided sampling."""

from manidp.policies.manidp.policy import ManiDPPolicy

__all__ = ["ManiDPPolicy"]
