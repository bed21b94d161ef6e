"""The expert profile for a guidance objective: SPD-GMM over (time, ellipsoid) of demonstrations.

`manidp.data.expert_profile` fits the plain BMEs (objective "bme"). The torque-aware objective
compares B_T = J T^-2 J^T (`manidp.manipulability.objective`), so its profile must be fitted on the
same quantity; this fits either from the demonstrations' joint values (their actions, the
quantity the guidance steers), with metadata naming robot, kind and objective so that
`ManiDPPolicy` refuses a profile of the other objective.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from manidp.errors import InvalidInputError, ShapeError
from manidp.learning.spd_gmm import SPDGMM
from manidp.manipulability.objective import objective_ellipsoid
from manidp.robot.dual_arm import DualArm


def fit_guidance_profile(
    times: Sequence[np.ndarray],
    joints: Sequence[np.ndarray],
    robot: str,
    kind: str = "bam",
    objective: str = "bme",
    n_components: int = 5,
    reg: float = 1e-4,
) -> SPDGMM:
    """SPD-GMM of the `objective` ellipsoids of the demonstrations.

    times: per demonstration (T_i,) seconds from its start; joints: per demonstration (T_i, 14) in
    the 14-value layout (radians; e.g. /action); robot a `DualArm.named` name; kind "bam" | "brm".
    The metadata holds robot, kind, objective and time_unit "s".
    """
    if len(times) != len(joints) or len(times) == 0:
        raise InvalidInputError(
            f"times and joints must list the same demonstrations (at least one), got {len(times)} and "
            f"{len(joints)}"
        )
    arm = DualArm.named(robot)
    t_all, x_all = [], []
    for i, (t, q) in enumerate(zip(times, joints, strict=True)):
        t, q = np.asarray(t, dtype=np.float64), np.asarray(q, dtype=np.float64)
        if t.ndim != 1 or q.ndim != 2 or len(t) != len(q):
            raise ShapeError(
                f"demonstration {i}: times (T,) and joints (T, 14) expected, got {t.shape}, {q.shape}"
            )
        t_all.append(t)
        x_all.append(objective_ellipsoid(arm, torch.from_numpy(q), kind, objective).numpy())
    model = SPDGMM(n_components, reg=reg).fit(np.concatenate(t_all), np.concatenate(x_all))
    model.metadata = {"robot": robot, "kind": kind, "objective": objective, "time_unit": "s"}
    return model
