"""Metrics over manipulability profiles."""

from __future__ import annotations

from typing import Any

import torch

from manidp.errors import ShapeError
from manidp.spd.checks import check_spd
from manidp.spd.riemann import distance_sq


def mra(demo: Any, reproduction: Any) -> torch.Tensor:
    """Manipulability reproduction accuracy MRA = exp(-mean_t d^2(demo_t, reproduction_t)).

    d is the affine-invariant distance (`manidp.spd.distance`), so MRA is invariant to the
    units and the frame of the ellipsoids and lies in (0, 1], 1 for an exact reproduction.
    This reads the paper's G_B = ||Log(B, B_hat)||^2 as the squared Riemannian distance; the
    ambient Frobenius norm of the log map is not invariant and is not used.

    demo, reproduction: (..., T, d, d) SPD, broadcastable. Returns (...) (a 0-d tensor for one pair).
    """
    demo, reproduction = check_spd(demo, "demo"), check_spd(reproduction, "reproduction")
    if demo.ndim < 3 or reproduction.ndim < 3:
        raise ShapeError(
            "demo and reproduction must be (..., T, d, d) profiles, "
            f"got {tuple(demo.shape)} and {tuple(reproduction.shape)}"
        )
    try:
        d2 = distance_sq(demo, reproduction, validate=False)
    except RuntimeError as err:
        raise ShapeError(
            f"demo {tuple(demo.shape)} and reproduction {tuple(reproduction.shape)} do not broadcast"
        ) from err
    return torch.exp(-d2.mean(-1))
