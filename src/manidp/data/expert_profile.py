"""The expert manipulability profile from recorded episodes (`manidp fit-bme --data`).

The paper learns the profile from five demonstrations; by default we take the five episodes with
the highest mean TCI (the most task-compatible postures). Each episode contributes its BMEs (BAM or
BRM, computed from /observations/qpos with the named robot, or read from /observations/bme) at
times t = step / fps seconds; an SPD-GMM is fitted to all (t, BME) pairs and regressed over time.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import torch

from manidp.data.dataset import episode_files
from manidp.errors import FileFormatError, InvalidInputError
from manidp.learning.spd_gmm import SPDGMM
from manidp.manipulability.metrics import mra
from manidp.robot.dual_arm import DualArm


@dataclass
class ProfileDemos:
    """Per selected episode: its file, times t (T_i,) in seconds, BMEs (T_i, 3, 3), mean TCI (or None)."""

    files: list[Path]
    t: list[np.ndarray]
    bme: list[np.ndarray]
    mean_tci: list[float | None]
    robot: str | None
    kind: str

    def flat(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self.t), np.concatenate(self.bme)

    def padded(self) -> tuple[np.ndarray, np.ndarray]:
        """(D, T_max) times and (D, T_max, 3, 3) BMEs, shorter episodes held at their last step (plots)."""
        n = max(len(t) for t in self.t)
        pad = lambda a: np.concatenate([a, np.repeat(a[-1:], n - len(a), axis=0)])  # noqa: E731
        return np.stack([pad(t) for t in self.t]), np.stack([pad(x) for x in self.bme])


def _read(path: Path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, float]:
    try:
        with h5py.File(path, "r") as f:
            if "/observations/qpos" not in f:
                raise FileFormatError(f"{path} lacks /observations/qpos (ALOHA layout expected)")
            qpos = np.asarray(f["/observations/qpos"], dtype=np.float64)
            bme = np.asarray(f["/observations/bme"], dtype=np.float64) if "/observations/bme" in f else None
            tci = np.asarray(f["/observations/tci"], dtype=np.float64) if "/observations/tci" in f else None
            fps = float(f.attrs.get("fps", 10.0))
    except OSError as err:
        raise FileFormatError(f"{path} is not a readable HDF5 file ({err})") from err
    return qpos, bme, tci, fps


def select_episodes(files: list[Path], select: str, tci: list[float | None]) -> list[int]:
    """Indices into `files` for a selection rule: "best-tci:K", "first:K" or "all"."""
    rule, _, count = select.partition(":")
    if rule == "all" and not count:
        return list(range(len(files)))
    if rule not in ("best-tci", "first") or not count.isdigit() or int(count) < 1:
        raise InvalidInputError(f"select must be 'best-tci:K', 'first:K' or 'all', got {select!r}")
    k = min(int(count), len(files))
    if rule == "first":
        return list(range(k))
    missing = [files[i].name for i, v in enumerate(tci) if v is None]
    if missing:
        raise FileFormatError(
            f"best-tci selection needs /observations/tci in every episode; {missing[:3]} lack it "
            "(use --select first:K or --episodes)"
        )
    order = np.argsort(-np.asarray(tci, dtype=np.float64), kind="stable")
    return sorted(int(i) for i in order[:k])


def load_profile_demos(
    folder: str | Path,
    robot: str | None = None,
    kind: str = "bam",
    select: str = "best-tci:5",
    episodes: list[str] | None = None,
) -> ProfileDemos:
    """Read and select the demonstrations. `episodes` (file names or stems in `folder`) overrides
    `select`. With `robot` the BMEs are computed from qpos (kind "bam" or "brm"); without, the
    files' /observations/bme are used."""
    if kind not in ("bam", "brm"):
        raise InvalidInputError(f"kind must be 'bam' or 'brm', got {kind!r}")
    files = episode_files(folder)
    if episodes:
        by_name = {f.name: i for i, f in enumerate(files)} | {f.stem: i for i, f in enumerate(files)}
        unknown = [e for e in episodes if e not in by_name]
        if unknown:
            raise InvalidInputError(f"episodes {unknown} are not in {folder}")
        rows = [_read(files[by_name[e]]) for e in episodes]
        chosen = [files[by_name[e]] for e in episodes]
    else:
        rows_all = [_read(f) for f in files]
        idx = select_episodes(files, select, [None if r[2] is None else float(r[2].mean()) for r in rows_all])
        rows, chosen = [rows_all[i] for i in idx], [files[i] for i in idx]
    arm = DualArm.named(robot) if robot is not None else None
    t, bme, tci = [], [], []
    for path, (qpos, stored, tci_steps, fps) in zip(chosen, rows, strict=True):
        if arm is not None:
            q = torch.from_numpy(qpos)
            stored = (arm.bam(q) if kind == "bam" else arm.brm(q)).numpy()
        elif stored is None:
            raise FileFormatError(f"{path} has no /observations/bme; pass robot= to compute it from qpos")
        t.append(np.arange(len(stored)) / fps)
        bme.append(stored)
        tci.append(None if tci_steps is None else float(tci_steps.mean()))
    return ProfileDemos(chosen, t, bme, tci, robot, kind)


def fit_expert_profile(demos: ProfileDemos, n_components: int = 5, reg: float = 1e-4) -> SPDGMM:
    """SPD-GMM over all (t, BME) pairs, with metadata naming the robot, kind and episodes."""
    t, x = demos.flat()
    model = SPDGMM(n_components, reg=reg).fit(t, x)
    model.metadata = {
        "robot": demos.robot,
        "kind": demos.kind,
        "time_unit": "s",
        "episodes": [f.name for f in demos.files],
    }
    return model


def reproduction_mra(model: SPDGMM, demos: ProfileDemos) -> list[float]:
    """MRA of each selected demonstration against the profile regressed at its own times."""
    return [
        float(mra(torch.as_tensor(x), model.regress(t)[0])) for t, x in zip(demos.t, demos.bme, strict=True)
    ]


def fit_profile_from_episodes(
    folder: str | Path,
    robot: str | None = None,
    kind: str = "bam",
    select: str = "best-tci:5",
    episodes: list[str] | None = None,
    n_components: int = 5,
    reg: float = 1e-4,
) -> tuple[SPDGMM, ProfileDemos, dict]:
    """Select the demonstrations of `folder`, fit the expert profile and score its reproduction
    (`manidp fit-bme --data`, `manidp bench`): (model, demos, summary) with the summary naming
    the episodes, their mean TCI, the sample count, the EM iterations and the MRA per
    demonstration (mean and population std)."""
    demos = load_profile_demos(folder, robot, kind, select, episodes)
    model = fit_expert_profile(demos, n_components, reg)
    per_demo = reproduction_mra(model, demos)
    summary = {
        "kind": kind,
        "robot": robot,
        "episodes": [f.name for f in demos.files],
        "mean_tci": demos.mean_tci,
        "n_samples": int(sum(len(t) for t in demos.t)),
        "em_iterations": model.n_iter_,
        "converged": model.converged_,
        "mra_mean": float(np.mean(per_demo)),
        "mra_std": float(np.std(per_demo)),
        "mra_per_demo": per_demo,
    }
    return model, demos, summary
