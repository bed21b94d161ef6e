"""How far the guided quantity (the ellipsoids of the actions) is from the profile's (measured joints).

    python benchmarks/guidance_target_demos.py DATA --kind bam|brm [--robot aloha] [--shifts 0 1 2] [--json]

For every episode of DATA (native HDF5, /action and /observations/qpos): the per-step squared
affine-invariant distance d^2(B(action_i), B(qpos_{i + s})) for each shift s, averaged over the
steps of an episode, then mean / median / max over episodes; separately for the compatible
episodes (posture attribute <= 0.25, the experts' level-hand range) when the files carry one.
Also the same for the demos' own profile sources: what a profile fitted to qpos (shift s) would
teach the guidance, compared with what the guidance evaluates (the actions).
"""

from __future__ import annotations

import argparse
import json

import h5py
import numpy as np
import torch

from manidp.data.dataset import episode_files
from manidp.robot import DualArm
from manidp.spd.riemann import distance_sq

COMPATIBLE_POSTURE = 0.25  # the experts' posture parameter: level hands (high capacity) below it


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("data")
    parser.add_argument("--kind", choices=("bam", "brm"), default="bam")
    parser.add_argument("--robot", default="aloha")
    parser.add_argument("--shifts", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    arm = DualArm.named(args.robot)
    ellipsoid = arm.bam if args.kind == "bam" else arm.brm
    per_shift: dict[int, list[float]] = {s: [] for s in args.shifts}
    push: dict[int, list[float]] = {s: [] for s in args.shifts}
    compatible: list[bool] = []
    for path in episode_files(args.data):
        with h5py.File(path, "r") as f:
            action = np.asarray(f["/action"], dtype=np.float64)
            qpos = np.asarray(f["/observations/qpos"], dtype=np.float64)
            posture = f.attrs.get("posture")
        compatible.append(posture is not None and float(posture) <= COMPATIBLE_POSTURE)
        b_act = ellipsoid(torch.from_numpy(action))
        b_q = ellipsoid(torch.from_numpy(qpos))
        # where the servo offset is large (the task pushes): |action - qpos| of the arm joints
        offset = np.abs(np.delete(action - qpos, [6, 13], axis=1)).max(1)
        for s in args.shifts:
            n = len(action) - s
            d2 = distance_sq(b_act[:n], b_q[s : s + n], validate=False).numpy()
            per_shift[s].append(float(d2.mean()))
            big = offset[:n] > 0.05
            push[s].append(float(d2[big].mean()) if big.any() else float("nan"))
    compatible_mask = np.array(compatible)
    out = {
        "data": args.data,
        "kind": args.kind,
        "episodes": len(compatible),
        "compatible": int(compatible_mask.sum()),
    }
    for s in args.shifts:
        v = np.array(per_shift[s])
        p = np.array(push[s])
        out[f"shift{s}"] = {
            "d2_mean_all": float(v.mean()),
            "d2_median_all": float(np.median(v)),
            "d2_mean_compatible": float(v[compatible_mask].mean()) if compatible_mask.any() else None,
            "d2_mean_incompatible": float(v[~compatible_mask].mean()) if (~compatible_mask).any() else None,
            "d2_mean_push_steps": float(np.nanmean(p)),
        }
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{args.data} ({args.kind}): {out['episodes']} episodes, {out['compatible']} compatible")
    print("shift  d2 all (mean / median)  compatible  incompatible  steps with |a - q| > 0.05 rad")
    for s in args.shifts:
        r = out[f"shift{s}"]
        print(
            f"{s:5d}  {r['d2_mean_all']:.4f} / {r['d2_median_all']:.4f}      "
            f"{r['d2_mean_compatible'] or float('nan'):.4f}      "
            f"{r['d2_mean_incompatible'] or float('nan'):.4f}"
            f"        {r['d2_mean_push_steps']:.4f}"
        )


if __name__ == "__main__":
    main()
