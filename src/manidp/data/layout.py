"""The 14-value layout of state and action (DESIGN): `[left joints 1..n, left gripper, right joints
1..n, right gripper]`, checked where data comes in, so that a recording of another width is refused
when it is read, not when a trained policy meets the robot.

`layout_width(robot)` is 2 n + 2 for the named robot's n joints per arm (both built-in robots,
ALOHA and the X-Trainer, have 6: 14 values); without a robot, DESIGN's 14. `motor_names` names
the values.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from manidp.errors import FileFormatError, InvalidInputError

DEFAULT_ARM_JOINTS = 6
"""Joints per arm of the layout DESIGN fixes (ALOHA, X-Trainer): 14 values per step."""


@lru_cache(maxsize=8)
def layout_width(robot: str | None = None) -> int:
    """Values per step of state and action on `robot` (a built-in name), or DESIGN's 14."""
    if robot is None:
        return 2 * DEFAULT_ARM_JOINTS + 2
    from manidp.robot.dual_arm import ROBOTS, DualArm

    if robot not in ROBOTS:
        raise InvalidInputError(f"robot must be one of {list(ROBOTS)}, got {robot!r}")
    return 2 * DualArm.named(robot).n_arm_joints + 2


def check_layout(source: object, arrays: dict[str, np.ndarray], robot: str | None = None) -> None:
    """Every array of `arrays` (name -> (T, k)) has the robot's `layout_width` values per step, or
    FileFormatError naming `source`, the array and the expected layout."""
    width = layout_width(robot)
    n = (width - 2) // 2
    on = f"robot {robot!r}" if robot is not None else "a 6-joint dual arm (ALOHA, X-Trainer)"
    for name, value in arrays.items():
        have = value.shape[1] if value.ndim == 2 else None
        if have != width:
            got = f"{have} values per step" if have is not None else f"shape {value.shape}"
            raise FileFormatError(
                f"{source}: {name} has {got}, expected {width} (on {on}: [left {n} joints, left gripper, "
                f"right {n} joints, right gripper])"
            )


def motor_names(robot: str | None, width: int) -> list[str]:
    """Names of the `width` values of state and action in DESIGN's layout: `left_<joint>` for the
    arm joints, `left_gripper`, then the right arm. The joints are the robot's own (ALOHA:
    waist ... wrist_rotate; X-Trainer: joint1 ... joint6), `joint_<i>` for any other robot."""
    n = (width - 2) // 2
    joints = [f"joint_{i}" for i in range(1, n + 1)]
    if robot == "aloha":
        from manidp.robot.aloha import ARM_JOINTS

        joints = list(ARM_JOINTS)
    elif robot == "nova2_xtrainer":
        joints = [f"joint{i}" for i in range(1, 7)]
    if width != 2 * n + 2 or len(joints) != n:
        return [f"value_{i}" for i in range(width)]
    return [f"{side}_{j}" for side in ("left", "right") for j in (*joints, "gripper")]
