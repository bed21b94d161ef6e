"""Scores of a reproduced manipulability profile against demonstrations (Table I of the paper)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from manidp.errors import ShapeError
from manidp.manipulability.metrics import mra
from manidp.spd.checks import is_spd
from manidp.spd.functions import nearest_spd
from manidp.utils.tensor import as_float64

NON_SPD_REL_FLOOR = 1e-6
"""Matrices outside the SPD cone are scored after projection onto it, with eigenvalues clipped
at this fraction of their largest one: a "ellipsoid" with a negative axis has no finite distance
to any real one, and this keeps the penalty large but finite. The count is always reported."""


@dataclass
class ReproductionScore:
    """MRA over demonstrations of one reproduced profile.

    mra_mean / mra_std: MRA of each demonstration against the reproduction, averaged over the
        demonstrations (non-SPD reproduced steps projected, see NON_SPD_REL_FLOOR).
    non_spd_steps: reproduced steps outside the SPD cone (of n_steps).
    mra_on_spd_steps: the same MRA restricted to the steps where the reproduction is SPD.
    """

    mra_mean: float
    mra_std: float
    mra_per_demo: list[float]
    non_spd_steps: int
    n_steps: int
    mra_on_spd_steps: float | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def score_reproduction(x_demo: Any, reproduction: Any) -> ReproductionScore:
    """x_demo (D, T, d, d) SPD demonstrations; reproduction (T, d, d) or (D, T, d, d) at their times."""
    x_demo = as_float64(x_demo, "demonstrations")
    rep = as_float64(reproduction, "reproduction")
    if x_demo.ndim != 4:
        raise ShapeError(f"demonstrations must be (D, T, d, d), got {tuple(x_demo.shape)}")
    rep = rep.expand_as(x_demo) if rep.ndim == 3 else rep
    if rep.shape != x_demo.shape:
        raise ShapeError(
            f"reproduction {tuple(rep.shape)} does not match demonstrations {tuple(x_demo.shape)}"
        )
    return score_profiles(list(x_demo), list(rep))


def score_profiles(x_demos: Sequence[Any], reproductions: Sequence[Any]) -> ReproductionScore:
    """Demonstrations of any lengths: x_demos[j] (T_j, d, d) SPD, reproductions[j] (T_j, d, d) at
    the same times (symmetric, not necessarily SPD). Scored as `score_reproduction`."""
    if len(x_demos) != len(reproductions) or not x_demos:
        raise ShapeError(
            f"need one reproduction per demonstration (at least one), got {len(x_demos)} demonstrations "
            f"and {len(reproductions)} reproductions"
        )
    per_demo, kept, bad, total = [], [], 0, 0
    for j, (x, r) in enumerate(zip(x_demos, reproductions, strict=True)):
        x, r = as_float64(x, f"demonstration {j}"), as_float64(r, f"reproduction {j}")
        if x.ndim != 3 or r.shape != x.shape:
            raise ShapeError(
                f"demonstration {j} must be (T, d, d) and its reproduction the same shape, got "
                f"{tuple(x.shape)} and {tuple(r.shape)}"
            )
        ok = is_spd(r)
        projected = torch.where(ok[..., None, None], r, nearest_spd(r, NON_SPD_REL_FLOOR))
        per_demo.append(float(mra(x, projected)))
        if bool(ok.any()):
            kept.append(float(mra(x[ok], projected[ok])))
        bad += int((~ok).sum())
        total += int(ok.numel())
    values = np.asarray(per_demo)
    return ReproductionScore(
        mra_mean=float(values.mean()),
        mra_std=float(values.std()),
        mra_per_demo=per_demo,
        non_spd_steps=bad,
        n_steps=total,
        mra_on_spd_steps=float(np.mean(kept)) if kept else None,
    )
