"""Which ellipsoid the guidance objective compares: the plain BME or its torque-aware form.

objective "bme": the paper's bimanual ellipsoid B(q) (translational BAM or BRM) with unit joint
    weights, B = J J^T-type (m^2 per rad^2 of joint motion).
objective "torque_bme": the same ellipsoid with the joints weighted by their inverse torque limits,
    T = diag(tau_max) (N m), normalised by their geometric mean tau_bar (so that it keeps the plain
    BME's scale and `COST_EPS` regularises both alike), i.e. for one arm

        B_T(q) = tau_bar^2 J T^-2 J^T,     (BAM: (B_T,l + B_T,r) / 4; BRM: J_rel (T/tau_bar)^-2 J_rel^T)

    the dynamic-manipulability form of the force ellipsoid (Yoshikawa, "Manipulability of robotic
    mechanisms", IJRR 4(2), 1985; Chiacchio, Chiaverini, Sciavicco & Siciliano, "Global task space
    manipulability ellipsoids for multiple-arm systems", IEEE T-RA 7(5), 1991): a static
    end-effector force f is reachable with joint torques tau = J^T f inside the limits'
    ellipsoid ||T^-1 tau|| <= 1 exactly when f^T J T^-2 J^T f <= 1, so (J T^-2 J^T)^-1 is the
    torque-bounded force ellipsoid and tau_bar (u^T B_T u)^-1/2 the guaranteed force along a unit u
    (N), as in `manidp.manipulability.tci.transmission_ratios`. The affine-invariant distance is
    invariant to inversion and scaling, so d^2(B_T, B_hat_T) = d^2(B_T^-1, B_hat_T^-1): guiding
    B_T towards a profile of B_T guides the torque-bounded force ellipsoid towards the expert's,
    and tau_bar changes nothing but the regularisation's relative size. With all limits equal
    (whatever their value) B_T is the plain B exactly.

The torque limits are the robot's own (`DualArm.limits.torque`: for ALOHA the identified actuator
limits the simulation uses, `manidp.robot.aloha.TORQUE_LIMITS`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import torch

from manidp.errors import InvalidInputError

if TYPE_CHECKING:
    from manidp.robot.dual_arm import DualArm

Objective = Literal["bme", "torque_bme"]
OBJECTIVES: tuple[str, ...] = ("bme", "torque_bme")


def objective_weights(arm: DualArm, objective: str) -> torch.Tensor | None:
    """The joint weighting of `objective`: None (unit) or (2n,) tau_bar / tau_max, left then right.

    Raises `InvalidInputError` for an unknown objective, or for "torque_bme" on a robot without
    (positive, finite) joint torque limits.
    """
    if objective not in OBJECTIVES:
        raise InvalidInputError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if objective == "bme":
        return None
    torque = None if arm.limits is None else arm.limits.torque
    if torque is None:
        raise InvalidInputError(
            f"objective 'torque_bme' needs the robot's joint torque limits; robot {arm.name!r} has none "
            "(DualArm.limits.torque)"
        )
    torque = torch.as_tensor(torque, dtype=torch.float64).reshape(-1)
    if not bool(torch.isfinite(torque).all()) or bool((torque <= 0).any()):
        raise InvalidInputError(
            f"objective 'torque_bme' needs positive finite torque limits; robot {arm.name!r} has "
            f"{torque.tolist()}"
        )
    tau_bar = torch.exp(torch.log(torque).mean())
    if bool((torque == torque[0]).all()):
        tau_bar = torque[0]  # equal limits: weights exactly 1
    return tau_bar / torque


def objective_ellipsoid(arm: DualArm, q: Any, kind: str = "bam", objective: str = "bme") -> torch.Tensor:
    """The ellipsoid the guidance compares, (..., 3, 3) float64, for q (..., 14) (or (..., 12)).

    kind "bam" or "brm" (translational block); objective as in the module docstring: "bme" is
    `arm.bam(q)` / `arm.brm(q)`, "torque_bme" the same with weights tau_bar / tau_max (both m^2
    per rad^2 of joint motion).
    """
    if kind not in ("bam", "brm"):
        raise InvalidInputError(f"kind must be 'bam' or 'brm', got {kind!r}")
    w = objective_weights(arm, objective)
    return arm.bam(q, w=w) if kind == "bam" else arm.brm(q, w=w)
