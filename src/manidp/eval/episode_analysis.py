"""`manidp analyze`: the bimanual manipulability of a recorded episode, as data and pictures.

Writes to OUT: bme.csv (per step: time, the 3x3 ellipsoid's 6 entries, eigenvalues, condition
number, TCI), analysis.json (the same as arrays plus a summary and the settings),
ellipsoids.png (ellipsoids along the path, three projections) and eigenvalues.png.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from manidp.data.episodes import read_qpos
from manidp.manipulability.tci import tci as tci_index
from manidp.robot import DualArm
from manidp.utils.io import write_json_atomic, write_text_atomic
from manidp.viz.episode import plot_eigenvalues_and_condition, plot_ellipsoids_along_path


def load_robot(name: str) -> DualArm:
    """A built-in robot by name (see `DualArm.named`)."""
    return DualArm.named(name)


@dataclass
class AnalysisConfig:
    robot: str = "aloha"
    kind: str = "bam"
    directions: list[list[float]] = field(
        default_factory=lambda: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    )
    kinds: list[str] = field(default_factory=lambda: ["velocity", "velocity", "velocity"])
    weights: list[float] | None = None


def analyze_episode(
    episode: str | Path, out: str | Path, cfg: AnalysisConfig | None = None
) -> dict[str, Any]:
    """Compute BAM or BRM per step of a native / ALOHA HDF5 `episode` and write the files listed in
    the module docstring."""
    qpos, fps = read_qpos(episode)
    return analyze_trajectory(qpos, fps, out, cfg, str(episode))


def analyze_trajectory(
    qpos: np.ndarray, fps: float, out: str | Path, cfg: AnalysisConfig | None = None, source: str = "episode"
) -> dict[str, Any]:
    """The same for a joint trajectory (T, 14) recorded at `fps` (from any reader of `manidp.data`)."""
    cfg = cfg or AnalysisConfig()
    if cfg.kind not in ("bam", "brm"):
        raise ValueError(f"kind must be 'bam' or 'brm', got {cfg.kind!r}")
    arm = load_robot(cfg.robot)
    episode = source
    q = torch.from_numpy(np.asarray(qpos, dtype=np.float64))
    ell = arm.bam(q) if cfg.kind == "bam" else arm.brm(q)
    tl, tr = arm.fk(q)
    if cfg.kind == "bam":
        positions, frame = (
            0.5 * (tl[:, :3, 3] + tr[:, :3, 3]),
            "world frame, drawn at the midpoint of the hands",
        )
    else:
        positions = (tl[:, :3, :3].mT @ (tr[:, :3, 3] - tl[:, :3, 3])[..., None]).squeeze(-1)
        frame = "left end-effector frame, drawn at the right hand's position"
    tci = tci_index(ell, torch.tensor(cfg.directions, dtype=torch.float64), cfg.kinds, cfg.weights)
    eig = torch.linalg.eigvalsh(ell)
    cond = eig[:, -1] / eig[:, 0]
    t = np.arange(len(qpos)) / fps

    out = Path(out)
    rows = io.StringIO()
    writer = csv.writer(rows)
    writer.writerow(
        [
            "step",
            "t",
            "m00",
            "m01",
            "m02",
            "m11",
            "m12",
            "m22",
            "eig_min",
            "eig_mid",
            "eig_max",
            "condition",
            "tci",
        ]
    )
    m = ell.numpy()
    for k in range(len(t)):
        writer.writerow(
            [
                k,
                f"{t[k]:.4f}",
                *(f"{m[k, i, j]:.9g}" for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))),
                *(f"{v:.9g}" for v in eig[k].tolist()),
                f"{float(cond[k]):.6g}",
                f"{float(tci[k]):.6f}",
            ]
        )
    write_text_atomic(out / "bme.csv", rows.getvalue())
    summary = {
        "episode": str(episode),
        "robot": cfg.robot,
        "kind": cfg.kind,
        "frame": frame,
        "steps": len(t),
        "fps": fps,
        "tci_mean": float(tci.mean()),
        "tci_min": float(tci.min()),
        "condition_min": float(cond.min()),
        "condition_max": float(cond.max()),
        "task_directions": cfg.directions,
        "task_kinds": cfg.kinds,
    }
    write_json_atomic(
        out / "analysis.json",
        {**summary, "t": t.tolist(), "bme": m.tolist(), "tci": tci.tolist(), "positions": positions.tolist()},
    )
    label = f"{cfg.robot}: {cfg.kind.upper()} of {Path(episode).name}"
    plot_ellipsoids_along_path(positions, ell, out / "ellipsoids.png", title=f"{label}: {frame}")
    plot_eigenvalues_and_condition(t, ell, out / "eigenvalues.png", tci=tci, title=label)
    return summary
