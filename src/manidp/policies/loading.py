"""Load any policy folder by its type, optionally switching ManiDP's guidance on or off."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from manidp.errors import FileFormatError
from manidp.learning.spd_gmm import SPDGMM
from manidp.policies.diffusion.policy import DiffusionPolicy, read_policy_metadata
from manidp.policies.gmr.policy import GMRPolicy
from manidp.policies.guidance import GuidanceConfig
from manidp.policies.manidp.policy import ManiDPPolicy


def load_policy(
    folder: str | Path,
    guidance: str | None = None,
    profile: str | Path | None = None,
    robot: str | None = None,
    **guidance_changes: Any,
) -> DiffusionPolicy | GMRPolicy:
    """The policy saved in `folder`.

    guidance: None keeps the folder's setting; "on" / "off" switch it (a ManiDP folder sampled
    with "off" is exactly DP). A DP folder with guidance "on" becomes ManiDP with `profile` (an
    SPDGMM JSON; its metadata supplies robot and kind unless given). `guidance_changes` override
    GuidanceConfig fields (scale, variant, clip, clip_value). A GMR folder takes no guidance; a
    `profile` given with it is attached for the evaluation's BME metrics.
    """
    if guidance not in (None, "on", "off"):
        raise ValueError(f"guidance must be 'on', 'off' or None, got {guidance!r}")
    meta = read_policy_metadata(folder)
    kind = meta.get("type")
    if kind == GMRPolicy.policy_type:
        if guidance == "on" or guidance_changes:
            raise ValueError(f"{folder} is a GMM-GMR policy: it has no guidance to switch on or tune")
        policy = GMRPolicy.from_pretrained(folder)
        policy.profile = SPDGMM.load(profile) if profile is not None else None
        return policy
    if kind == ManiDPPolicy.policy_type:
        policy = ManiDPPolicy.from_pretrained(folder)
        if profile is not None:
            raise ValueError(f"{folder} is a ManiDP folder with its own profile; do not pass another")
        enabled = None if guidance is None else guidance == "on"
        return policy.with_guidance(enabled, **guidance_changes)
    if kind != DiffusionPolicy.policy_type:
        raise FileFormatError(f"{folder} holds an unknown policy type {kind!r}")
    policy = DiffusionPolicy.from_pretrained(folder)
    model = SPDGMM.load(profile) if profile is not None else None
    if guidance != "on":
        if guidance_changes:
            raise ValueError(f"guidance settings {sorted(guidance_changes)} need guidance 'on'")
        policy.profile = model
        return policy
    if model is None:
        raise ValueError(f"{folder} is a DP folder: guidance 'on' needs profile= (an SPD-GMR profile JSON)")
    robot = robot or model.metadata.get("robot")
    if robot is None:
        raise ValueError("the profile does not name its robot; pass robot= (e.g. 'aloha')")
    changes = {"kind": model.metadata.get("kind", "bam"), **guidance_changes}
    return ManiDPPolicy.from_diffusion(policy, model, robot, GuidanceConfig(**changes))
