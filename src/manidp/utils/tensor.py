"""Conversion of user input (numpy arrays, lists, tensors) to float64 torch tensors."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from manidp.errors import InvalidInputError, ShapeError

DTYPE = torch.float64


def as_float64(x: Any, name: str = "input") -> torch.Tensor:
    """Return `x` as a float64 tensor; autograd history of tensor inputs is kept."""
    if isinstance(x, torch.Tensor):
        if not (x.is_floating_point() or x.dtype in (torch.int32, torch.int64)):
            raise ShapeError(f"{name} must hold real numbers, got a tensor of dtype {x.dtype}")
        return x.to(DTYPE)
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ShapeError(f"{name} must be an array of real numbers ({err})") from err
    return torch.from_numpy(arr.copy())


def check_finite(x: torch.Tensor, name: str) -> None:
    if not bool(torch.isfinite(x).all()):
        bad = int((~torch.isfinite(x)).sum())
        raise InvalidInputError(f"{name} contains {bad} NaN or inf value(s); expected finite numbers")
