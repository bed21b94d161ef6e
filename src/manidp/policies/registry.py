"""Policies that `manidp.train` can train, by name: (config class, policy class)."""

from __future__ import annotations

from manidp.errors import InvalidInputError
from manidp.policies.act import ACTConfig, ACTPolicy
from manidp.policies.diffusion import DiffusionConfig, DiffusionPolicy

POLICIES: dict[str, tuple[type, type]] = {
    "dp": (DiffusionConfig, DiffusionPolicy),
    "act": (ACTConfig, ACTPolicy),
}


def policy_classes(name: str) -> tuple[type, type]:
    """(config class, policy class) of a trainable policy: "dp" (also ManiDP's network) or "act"."""
    if name not in POLICIES:
        raise InvalidInputError(f"policy must be one of {sorted(POLICIES)}, got {name!r}")
    return POLICIES[name]
