"""Load any policy folder by its type, optionally switching ManiDP's guidance on or off."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from manidp.errors import FileFormatError, InvalidInputError, ManidpError
from manidp.learning.spd_gmm import SPDGMM
from manidp.policies.act.policy import ACTPolicy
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
) -> DiffusionPolicy | ACTPolicy | GMRPolicy:
    """The policy saved in `folder`.

    guidance: None keeps the folder's setting; "on" / "off" switch it (a ManiDP folder sampled
    with "off" is exactly DP). A DP folder with guidance "on" becomes ManiDP with `profile` (an
    SPDGMM JSON; its metadata supplies robot, kind and objective unless given). `guidance_changes`
    override GuidanceConfig fields (scale, variant, clip, clip_value, window, objective). A GMR
    folder takes no guidance; a `profile` given with it is attached for the evaluation's BME metrics.
    """
    if guidance not in (None, "on", "off"):
        raise InvalidInputError(f"guidance must be 'on', 'off' or None, got {guidance!r}")
    meta = read_policy_metadata(folder)
    kind = meta.get("type")
    if kind == ACTPolicy.policy_type:
        if guidance == "on" or profile is not None or guidance_changes:
            raise InvalidInputError(
                f"{folder} is an ACT folder: manipulability guidance applies to DP folders only"
            )
        return ACTPolicy.from_pretrained(folder)
    if kind == GMRPolicy.policy_type:
        if guidance == "on" or guidance_changes:
            raise InvalidInputError(f"{folder} is a GMM-GMR policy: it has no guidance to switch on or tune")
        policy = GMRPolicy.from_pretrained(folder)
        policy.profile = SPDGMM.load(profile) if profile is not None else None
        return policy
    if kind == ManiDPPolicy.policy_type:
        if profile is not None:
            raise InvalidInputError(
                f"{folder} is a ManiDP folder with its own profile; do not pass --profile"
            )
        try:
            policy = ManiDPPolicy.from_pretrained(folder)
        except ManidpError:
            raise
        except (TypeError, ValueError) as err:  # config values the constructors refuse
            raise FileFormatError(
                f"{Path(folder) / 'config.json'} holds bad ManiDP settings ({err})"
            ) from err
        enabled = None if guidance is None else guidance == "on"
        try:
            return policy.with_guidance(enabled, **guidance_changes)
        except ManidpError:
            raise
        except (TypeError, ValueError) as err:
            raise InvalidInputError(f"guidance settings {guidance_changes} for {folder}: {err}") from err
    if kind != DiffusionPolicy.policy_type:
        raise FileFormatError(f"{folder} holds an unknown policy type {kind!r}")
    policy = DiffusionPolicy.from_pretrained(folder)
    model = SPDGMM.load(profile) if profile is not None else None
    if guidance != "on":
        if guidance_changes:
            raise InvalidInputError(
                f"{folder} is a DP folder: guidance settings {sorted(guidance_changes)} need guidance 'on' "
                "(and a profile)"
            )
        policy.profile = model
        return policy
    if model is None:
        raise InvalidInputError(
            f"{folder} is a DP folder: guidance 'on' needs profile= (--profile, an SPD-GMR profile JSON)"
        )
    robot = robot or model.metadata.get("robot")
    if robot is None:
        raise InvalidInputError(f"the profile {profile} does not name its robot; pass robot= (e.g. 'aloha')")
    changes = {
        "kind": model.metadata.get("kind", "bam"),
        "objective": model.metadata.get("objective", "bme"),
        **guidance_changes,
    }
    try:
        guidance_config = GuidanceConfig(**changes)
        return ManiDPPolicy.from_diffusion(policy, model, robot, guidance_config)
    except ValueError as err:  # settings that do not fit the profile (robot, kind, variant)
        raise InvalidInputError(f"guidance of {folder} with profile {profile}: {err}") from err
