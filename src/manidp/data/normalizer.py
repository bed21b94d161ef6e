"""Min/max normalisation to [-1, 1], with statistics that travel with a policy (JSON)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from manidp.errors import FileFormatError, ShapeError

RANGE_EPS = 1e-6  # dimensions whose range is below this are constant: mapped to 0 and back to their value


@dataclass
class MinMaxNormalizer:
    """x -> 2 (x - min) / (max - min) - 1 per dimension (last axis); constant dimensions map to 0."""

    minimum: np.ndarray
    maximum: np.ndarray

    @classmethod
    def fit(cls, data: np.ndarray) -> MinMaxNormalizer:
        """Statistics over all leading axes of `data` (..., D)."""
        data = np.asarray(data, dtype=np.float64)
        if data.ndim < 1 or data.size == 0:
            raise ShapeError(f"need a non-empty (..., D) array to fit a normaliser, got shape {data.shape}")
        if not np.isfinite(data).all():
            raise ShapeError("cannot fit a normaliser to data with NaN or inf")
        flat = data.reshape(-1, data.shape[-1])
        return cls(flat.min(0), flat.max(0))

    @property
    def dim(self) -> int:
        return int(self.minimum.shape[0])

    def _scale_offset(self, like: Any) -> tuple[Any, Any, Any]:
        span = self.maximum - self.minimum
        constant = span < RANGE_EPS
        scale = np.where(constant, 1.0, 2.0 / np.where(constant, 1.0, span))
        offset = np.where(constant, -self.minimum, -self.minimum * scale - 1.0)
        if isinstance(like, torch.Tensor):
            as_t = lambda a: torch.as_tensor(a, dtype=like.dtype, device=like.device)  # noqa: E731
            return as_t(scale), as_t(offset), torch.as_tensor(constant, device=like.device)
        return scale, offset, constant

    def _check(self, x: Any) -> None:
        if x.shape[-1] != self.dim:
            raise ShapeError(
                f"expected (..., {self.dim}) values for this normaliser, got shape {tuple(x.shape)}"
            )

    def normalize(self, x: Any) -> Any:
        """numpy or torch (..., D) -> the same type in [-1, 1] (for data inside the fitted range)."""
        self._check(x)
        scale, offset, _ = self._scale_offset(x)
        return x * scale + offset

    def unnormalize(self, y: Any) -> Any:
        """Inverse of `normalize` (constant dimensions come back as their constant value)."""
        self._check(y)
        scale, offset, constant = self._scale_offset(y)
        x = (y - offset) / scale
        if isinstance(y, torch.Tensor):
            return torch.where(constant, torch.as_tensor(self.minimum, dtype=y.dtype, device=y.device), x)
        return np.where(constant, self.minimum, x)

    def to_dict(self) -> dict[str, Any]:
        return {"type": "minmax", "min": self.minimum.tolist(), "max": self.maximum.tolist()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MinMaxNormalizer:
        if (
            not isinstance(data, dict)
            or data.get("type") != "minmax"
            or "min" not in data
            or "max" not in data
        ):
            raise FileFormatError(f"not a min/max normaliser: {str(data)[:80]}")
        try:
            lo, hi = np.asarray(data["min"], dtype=np.float64), np.asarray(data["max"], dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise FileFormatError(f"normaliser min / max must be lists of numbers ({err})") from err
        if lo.shape != hi.shape or lo.ndim != 1:
            raise FileFormatError(
                f"normaliser min and max must be vectors of one length, got {lo.shape} and {hi.shape}"
            )
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()) or (hi < lo).any():
            raise FileFormatError("normaliser min and max must be finite, with min <= max")
        return cls(lo, hi)
