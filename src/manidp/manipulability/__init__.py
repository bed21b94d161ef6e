"""Manipulability ellipsoids of single and dual arms, and the metrics built on them.

For users with their own kinematics everything here takes raw Jacobians and poses;
`manidp.robot.DualArm` computes the same quantities from joint angles.
"""

from manidp.manipulability.cost import manipulability_cost
from manidp.manipulability.ellipsoids import (
    bam,
    brm,
    force_ellipsoid,
    grasp_matrix,
    relative_jacobian,
    translational_bam,
    velocity_ellipsoid,
)
from manidp.manipulability.metrics import mra
from manidp.manipulability.tci import tci

__all__ = [
    "bam",
    "brm",
    "force_ellipsoid",
    "grasp_matrix",
    "manipulability_cost",
    "mra",
    "relative_jacobian",
    "tci",
    "translational_bam",
    "velocity_ellipsoid",
]
