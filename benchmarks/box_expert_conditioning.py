"""How smoothly box lifting's scripted expert maps the box's pose to its arms' joint targets.

    python benchmarks/box_expert_conditioning.py [--postures 0.1 0.5 0.9] [--json]

For each posture s the expert's first plan (`first_solution` at the clear pose, `CLEAR_GAP` out of
the faces: the joint targets its later plans warm-start from) is solved on a grid over the box's
placement (x = 0; y over `PLACE_Y` in 5 steps of 5.5 cm; yaw over +-`YAW_RANGE` in 7 steps of
10 deg). Printed per posture: the largest change of any arm joint between neighbouring grid
placements [rad] and which joint, the smallest singular value of either arm's Jacobian over the
grid (0 at a kinematic singularity; near one the IK solution moves by up to |dx| / sigma), and the
left arm's waist and forearm roll for a box at y = 0.5 m with yaw -5, 0 and +5 deg. A policy learns
this map from about a hundred demonstrations: where neighbouring placements ask for joint targets
radians apart, it cannot interpolate them (`manidp demo-error` shows where its actions are off).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import torch

from manidp.robot.dual_arm import DualArm
from manidp.sim.tasks import box_lifting as box

JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")


def first_plan(arm: DualArm, y: float, yaw: float, s: float) -> np.ndarray:
    """(14,) the expert's first joint targets for a box at (0, y) with `yaw` (rad), posture s."""
    pitch = box.posture_pitch(s)
    q = np.zeros(14)
    centre = np.array([0.0, y, 0.0])
    for side in (0, 1):
        pad = box.pad_target(side, centre, yaw, pitch, box.CLEAR_GAP)
        q[7 * side : 7 * side + 6] = box.first_solution(arm, side, pad, yaw, pitch)
    return q


def posture_row(arm: DualArm, s: float) -> dict:
    ys = np.linspace(*box.PLACE_Y, 5)
    yaws = np.linspace(-box.YAW_RANGE, box.YAW_RANGE, 7)
    grid = np.array([[first_plan(arm, y, a, s) for a in yaws] for y in ys])  # (5, 7, 14)
    arms = np.r_[0:6, 7:13]
    steps = [np.abs(np.diff(grid, axis=k))[..., arms].reshape(-1, 12) for k in (0, 1)]
    worst = np.concatenate(steps)
    where = int(np.unravel_index(worst.argmax(), worst.shape)[1])
    sigma = arm.smallest_singular_values(torch.as_tensor(grid.reshape(-1, 14)))
    near = {
        f"{deg:+d}": first_plan(arm, 0.5, math.radians(deg), s)[[0, 3]].round(3).tolist()
        for deg in (-5, 0, 5)
    }
    return {
        "posture": s,
        "pitch_rad": box.posture_pitch(s),
        "max_joint_step_rad": float(worst.max()),
        "max_step_joint": f"{('left', 'right')[where // 6]}/{JOINTS[where % 6]}",
        "median_joint_step_rad": float(np.median(worst.max(1))),
        "min_singular_value": float(sigma.min()),
        "left_waist_roll_at_yaw_deg": near,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--postures", type=float, nargs="+", default=[0.1, 0.5, 0.9])
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args()
    torch.set_num_threads(1)
    arm = DualArm.aloha()
    rows = [posture_row(arm, s) for s in args.postures]
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print("box lifting's expert, first plan over the placement grid (x = 0; y 5 x 5.5 cm; yaw 7 x 10 deg)")
    for r in rows:
        near = "; ".join(
            f"{k} deg: {v[0]:+.2f}, {v[1]:+.2f}" for k, v in r["left_waist_roll_at_yaw_deg"].items()
        )
        print(
            f"  s {r['posture']:.2f} (pitch {r['pitch_rad']:.2f} rad): largest joint step between"
            f" neighbouring placements {r['max_joint_step_rad']:.2f} rad ({r['max_step_joint']}),"
            f" median {r['median_joint_step_rad']:.2f}; smallest Jacobian singular value"
            f" {r['min_singular_value']:.3f}; left waist, forearm roll at y 0.5 m, yaw {near}"
        )


if __name__ == "__main__":
    main()
