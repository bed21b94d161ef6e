"""Manipulability ellipsoids of single and dual arms, and the metrics built on them."""

from manidp.manipulability.ellipsoids import force_ellipsoid, translational_bam, velocity_ellipsoid
from manidp.manipulability.metrics import mra

__all__ = ["force_ellipsoid", "mra", "translational_bam", "velocity_ellipsoid"]
