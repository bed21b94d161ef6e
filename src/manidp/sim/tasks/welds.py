"""Weld equality constraints switched on at run time, at the bodies' current relative pose."""

from __future__ import annotations

import mujoco
import numpy as np


def weld_at_current_pose(model: mujoco.MjModel, data: mujoco.MjData, eq: int) -> None:
    """Activate weld `eq` so that it holds its two bodies at their pose relative to each other now.

    The weld's relpose (eq_data[3:10]) is body2's pose in body1's frame (position, quaternion w x y
    z); the anchor is body1's origin and the torque scale 1. Call after mj_step / mj_kinematics,
    so that xpos / xmat are current. Nothing jumps when it engages: the constraint starts satisfied.
    """
    b1, b2 = model.eq_obj1id[eq], model.eq_obj2id[eq]
    r1 = data.xmat[b1].reshape(3, 3)
    rel_quat = np.zeros(4)
    mujoco.mju_mat2Quat(rel_quat, (r1.T @ data.xmat[b2].reshape(3, 3)).reshape(-1))
    model.eq_data[eq, 0:3] = 0.0
    model.eq_data[eq, 3:6] = r1.T @ (data.xpos[b2] - data.xpos[b1])
    model.eq_data[eq, 6:10] = rel_quat
    model.eq_data[eq, 10] = 1.0
    data.eq_active[eq] = 1
