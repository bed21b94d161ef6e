"""Manipulability ellipsoids of single and dual arms, and the metrics built on them.

For users with their own kinematics the ellipsoid formulas take raw Jacobians and poses (they
are implemented next to the kinematics, in `manidp.robot.ellipsoids`, and re-exported here);
`manidp.robot.DualArm` computes the same quantities from joint angles.
"""

from manidp.manipulability.cost import manipulability_cost, manipulability_cost_and_grad
from manidp.manipulability.metrics import mra
from manidp.manipulability.objective import OBJECTIVES, objective_ellipsoid, objective_weights
from manidp.manipulability.tci import capacity_margin, capacity_tci, tci, transmission_ratios
from manidp.robot.ellipsoids import (
    bam,
    brm,
    force_ellipsoid,
    grasp_matrix,
    relative_jacobian,
    translational_bam,
    velocity_ellipsoid,
)

__all__ = [
    "OBJECTIVES",
    "bam",
    "brm",
    "capacity_margin",
    "capacity_tci",
    "force_ellipsoid",
    "grasp_matrix",
    "manipulability_cost",
    "manipulability_cost_and_grad",
    "mra",
    "objective_ellipsoid",
    "objective_weights",
    "relative_jacobian",
    "tci",
    "translational_bam",
    "transmission_ratios",
    "velocity_ellipsoid",
]
