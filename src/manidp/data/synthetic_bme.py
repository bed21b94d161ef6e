"""Synthetic bimanual manipulability demonstrations from a two-arm spatial robot.

Two anthropomorphic 3-DoF arms (waist, shoulder, elbow; standard DH, metres) stand 0.6 m apart
and face +y. A scenario is a joint-space waypoint plan shared by both arms; each demonstration
varies it the way teleoperators do: its own timing (a monotone time warp), waypoint offsets
and a constant offset between the arms. The recorded profile is the translational BAM
(M_l + M_r) / 4 of the two arms' velocity ellipsoids, at 10 Hz.

Scenarios:
    turning: the arms reach out until the elbows are nearly straight while the waists sweep
        1.6 rad; the ellipsoids become elongated (condition number above 100) and turn.
    gentle: small motions around a bent-elbow posture; round ellipsoids changing slowly.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch

from manidp.data.bme_npz import BMEDemos
from manidp.robot.ellipsoids import translational_bam
from manidp.robot.serial_chain import DHChain, DHJoint

ARM_DH = (
    DHJoint(d=0.25, a=0.0, alpha=math.pi / 2),  # waist
    DHJoint(d=0.0, a=0.30, alpha=0.0),  # shoulder
    DHJoint(d=0.0, a=0.28, alpha=0.0),  # elbow (0 = stretched)
)

# Waypoints (phase, waist, shoulder, elbow) in radians.
SCENARIOS: dict[str, np.ndarray] = {
    "turning": np.array(
        [
            [0.00, -0.80, 0.15, 1.70],
            [0.35, -0.30, 0.35, 0.60],
            [0.65, 0.40, 0.45, 0.45],
            [1.00, 0.80, 0.25, 1.10],
        ]
    ),
    "gentle": np.array(
        [
            [0.00, -0.15, 0.50, 1.55],
            [0.50, 0.00, 0.58, 1.40],
            [1.00, 0.15, 0.52, 1.50],
        ]
    ),
}


@dataclass
class SyntheticBMEConfig:
    """What to synthesise. Angles in radians, times in seconds."""

    scenario: str = "turning"
    n_demos: int = 5
    n_steps: int = 100
    dt: float = 0.1
    waypoint_noise: float = 0.02
    arm_offset_noise: float = 0.02
    time_warp: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {self.scenario!r}")
        if self.n_demos < 1 or self.n_steps < 2:
            raise ValueError(f"need n_demos >= 1 and n_steps >= 2, got {self.n_demos} and {self.n_steps}")
        if not 0 <= self.time_warp < 1:
            raise ValueError(f"time_warp must lie in [0, 1) to keep time monotone, got {self.time_warp}")


def _base(x: float) -> torch.Tensor:
    """Base pose at (x, 0, 0) rotated by +pi/2 about z, so that waist 0 reaches along +y."""
    pose = torch.eye(4, dtype=torch.float64)
    pose[:2, :2] = torch.tensor([[0.0, -1.0], [1.0, 0.0]], dtype=torch.float64)
    pose[0, 3] = x
    return pose


def synthetic_arms() -> tuple[DHChain, DHChain]:
    """The left and right arms of the synthetic robot."""
    return DHChain(ARM_DH, base=_base(-0.3)), DHChain(ARM_DH, base=_base(0.3))


def _min_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _interpolate(waypoints: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Minimum-jerk blend between consecutive waypoints: phase (T,) -> joints (T, n)."""
    knots, values = waypoints[:, 0], waypoints[:, 1:]
    seg = np.clip(np.searchsorted(knots, phase, side="right") - 1, 0, len(knots) - 2)
    s = (phase - knots[seg]) / (knots[seg + 1] - knots[seg])
    blend = _min_jerk(np.clip(s, 0.0, 1.0))[:, None]
    return values[seg] * (1 - blend) + values[seg + 1] * blend


def synthesize_bme_demos(config: SyntheticBMEConfig | None = None) -> BMEDemos:
    """Demonstrations of the configured scenario: t (D, T), X (D, T, 3, 3) BAM, q (D, T, 6)."""
    cfg = config or SyntheticBMEConfig()
    rng = np.random.default_rng(cfg.seed)
    base_plan = SCENARIOS[cfg.scenario]
    s = np.linspace(0.0, 1.0, cfg.n_steps)
    t = np.arange(cfg.n_steps) * cfg.dt
    left_arm, right_arm = synthetic_arms()
    qs = []
    for _ in range(cfg.n_demos):
        plan = base_plan.copy()
        plan[:, 1:] += rng.normal(0.0, cfg.waypoint_noise, size=plan[:, 1:].shape)
        warp = rng.uniform(-cfg.time_warp, cfg.time_warp)
        phase = s + warp * np.sin(2 * np.pi * s) / (2 * np.pi)
        q_left = _interpolate(plan, phase)
        q_right = q_left + rng.normal(0.0, cfg.arm_offset_noise, size=3)
        qs.append(np.concatenate([q_left, q_right], axis=-1))
    q = torch.from_numpy(np.stack(qs))
    bam = translational_bam(left_arm.jacobian(q[..., :3]), right_arm.jacobian(q[..., 3:]))
    meta = {"source": "manidp.data.synthetic_bme", "representation": "bam", **asdict(cfg)}
    return BMEDemos(
        t=np.broadcast_to(t, (cfg.n_demos, cfg.n_steps)).copy(), X=bam.numpy(), q=q.numpy(), meta=meta
    )
