"""Scores of a reproduced manipulability profile against demonstrations (Table I of the paper)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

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
    ok = is_spd(rep)
    projected = torch.where(ok[..., None, None], rep, nearest_spd(rep, NON_SPD_REL_FLOOR))
    per_demo = mra(x_demo, projected)
    kept = [mra(x_demo[j, ok[j]], projected[j, ok[j]]) for j in range(x_demo.shape[0]) if bool(ok[j].any())]
    on_spd = float(torch.stack(kept).mean()) if kept else None
    values = per_demo.numpy()
    return ReproductionScore(
        mra_mean=float(values.mean()),
        mra_std=float(values.std()),
        mra_per_demo=[float(v) for v in values],
        non_spd_steps=int((~ok).sum()),
        n_steps=int(ok.numel()),
        mra_on_spd_steps=on_spd,
    )
