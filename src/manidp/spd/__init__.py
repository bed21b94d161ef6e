"""Geometry of symmetric positive-definite matrices (affine-invariant metric), batched in torch.

Everything works in float64 on (..., d, d) tensors; numpy arrays are accepted.
"""

from manidp.spd.checks import check_spd, check_symmetric, is_spd
from manidp.spd.functions import expm, logm, nearest_spd, sqrtm
from manidp.spd.mandel import congruence_matrix, mandel, unmandel, unvech, vech
from manidp.spd.mean import mean
from manidp.spd.riemann import (
    DistanceReference,
    distance,
    distance_sq,
    exp_map,
    geodesic,
    inner,
    log_map,
    transport,
    transport_operator,
)

__all__ = [
    "DistanceReference",
    "check_spd",
    "check_symmetric",
    "congruence_matrix",
    "distance",
    "distance_sq",
    "exp_map",
    "expm",
    "geodesic",
    "inner",
    "is_spd",
    "log_map",
    "logm",
    "mandel",
    "mean",
    "nearest_spd",
    "sqrtm",
    "transport",
    "transport_operator",
    "unmandel",
    "unvech",
    "vech",
]
