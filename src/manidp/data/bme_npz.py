"""Manipulability demonstrations as `.npz` files: `t` and `X`, with an optional demo axis.

Keys: `t` (D, T) or (N,) seconds; `X` (D, T, d, d) or (N, d, d) SPD; optional `q` (D, T, n)
joint angles in radians and `meta` (a JSON string). Read with `allow_pickle=False`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from manidp.errors import FileFormatError, ShapeError
from manidp.spd.checks import check_spd
from manidp.utils.io import write_atomic


@dataclass
class BMEDemos:
    """D demonstrations of T steps: t (D, T) seconds, X (D, T, d, d) SPD, q (D, T, n) or None."""

    t: np.ndarray
    X: np.ndarray
    q: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=np.float64)
        self.X = np.asarray(self.X, dtype=np.float64)
        if self.t.ndim == 1:  # a flat set of samples is one "demonstration"
            self.t, self.X = self.t[None], self.X[None]
            self.q = None if self.q is None else np.asarray(self.q)[None]
        if self.t.ndim != 2:
            raise ShapeError(f"t must be (N,) or (D, T), got shape {self.t.shape}")
        if self.X.ndim != 4 or self.X.shape[:2] != self.t.shape or self.X.shape[-1] != self.X.shape[-2]:
            raise ShapeError(f"X must be (D, T, d, d) matching t {self.t.shape}, got shape {self.X.shape}")
        if not np.isfinite(self.t).all():
            raise ShapeError("t contains NaN or inf")
        check_spd(self.X, "X")
        if self.q is not None:
            self.q = np.asarray(self.q, dtype=np.float64)
            if self.q.shape[:2] != self.t.shape:
                raise ShapeError(f"q must be (D, T, n) matching t {self.t.shape}, got shape {self.q.shape}")

    @property
    def n_demos(self) -> int:
        return self.t.shape[0]

    def flat(self) -> tuple[np.ndarray, np.ndarray]:
        """All samples pooled: t (D*T,), X (D*T, d, d)."""
        d = self.X.shape[-1]
        return self.t.reshape(-1), self.X.reshape(-1, d, d)


def save_bme_npz(path: str | Path, demos: BMEDemos) -> Path:
    """Write demonstrations to `path` (.npz, atomic)."""
    arrays: dict[str, np.ndarray] = {"t": demos.t, "X": demos.X, "meta": np.array(json.dumps(demos.meta))}
    if demos.q is not None:
        arrays["q"] = demos.q
    return write_atomic(path, lambda tmp: np.savez(tmp, **arrays))


def load_bme_npz(path: str | Path) -> BMEDemos:
    """Read demonstrations written by `save_bme_npz` (or any .npz with `t` and `X`)."""
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"no demonstration file at {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("t", "X") if k not in data.files]
            if missing:
                raise FileFormatError(
                    f"{path} lacks the key(s) {missing}; expected 't' (time) and 'X' (SPD matrices)"
                )
            q = data["q"] if "q" in data.files else None
            meta = json.loads(str(data["meta"])) if "meta" in data.files else {}
            return BMEDemos(t=data["t"], X=data["X"], q=q, meta=meta)
    except (OSError, ValueError) as err:
        if isinstance(err, (FileFormatError, ShapeError)) or "SPD" in type(err).__name__:
            raise
        raise FileFormatError(f"{path} is not a readable .npz file ({err})") from err
