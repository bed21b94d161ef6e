"""The expert manipulability profile from recorded episodes (`manidp fit-bme --data`).

The paper learns the profile from five demonstrations; by default we take the five episodes with
the highest mean TCI (the most task-compatible postures) where every episode carries its TCI
(/observations/tci, as the simulator's demonstrations do). Recordings of real robots (ALOHA /
X-Trainer HDF5, LeRobot) carry none, and it cannot be computed from them honestly: TCI rates a
posture against the task's directions and whether force or speed matters along each (the capacity
TCI also against the task's demands), which the data does not name; any directions assumed here
would rank the demonstrations by an invented task. So without TCI the default takes all episodes:
with nothing to prefer one demonstration over another, all of them give the profile of the
operators' postures with the least variance. Each episode contributes its BMEs (BAM or BRM) at
times t = step / fps seconds; an SPD-GMM is fitted to all (t, BME) pairs and regressed over time.

Which configurations the BMEs describe (`source`):
- "actions": the joint values of /action (the commanded servo setpoints), with the named robot's
  kinematics. The guidance evaluates exactly these (the ellipsoids of the sampled actions), so a
  profile of the actions describes the same quantity it is compared with.
- "qpos": the measured joints /observations/qpos (computed with the robot, or /observations/bme as
  stored). Where a task pushes, the setpoints are offset from the measured joints by Kp^-1 J^T f,
  and action j reaches the joints only at step j + 1: `shift` = 1 assigns the BME of qpos at step
  i + 1 to time i (the posture the action of step i leads to).
`shift` = N in general assigns sample i + N to time i / fps (the last N steps are dropped).

`objective` "torque_bme" fits the torque-aware ellipsoid instead (`manidp.manipulability.objective`,
the robot's joints weighted by their inverse torque limits): the profile of what ManiDP's
torque-aware guidance compares. It needs the robot; the metadata names the objective.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import torch

from manidp.data.dataset import episode_files
from manidp.errors import FileFormatError, InvalidInputError
from manidp.learning.spd_gmm import SPDGMM
from manidp.manipulability.metrics import mra
from manidp.manipulability.objective import OBJECTIVES, objective_ellipsoid
from manidp.robot.dual_arm import DualArm

SOURCES = ("actions", "qpos")
DEFAULT_SOURCE = "actions"
"""The profile source of `load_profile_demos` (and `manidp fit-bme --data`) when none is given.

"actions" was chosen on validation seeds (box lifting, seeds 40000-40079, the default guidance
scale, profiles of the best-TCI five of 100 mixed-posture demonstrations, two DP checkpoints:
trained on 100 compatible / on the 100 mixed-posture demonstrations): ManiDP with the actions'
profile succeeded in 77/80 / 71/80, with the measured joints' profile in 74/80 / 70/80 (shift 0
and 1 alike), DP in 65/80 / 66/80; no episode succeeded with a qpos profile and failed with the
actions' one (+3/-0 and +1/-0 discordant). The differences between the targets are not
significant (exact McNemar p = 0.25 and 1.0): the actions' profile is kept because it describes
the quantity the guidance evaluates and did no worse. See benchmarks/guidance_target_eval.py.
"""
DEFAULT_SHIFT = 0
DEFAULT_SELECT = "best-tci:5"
"""The selection when none is given and every episode carries TCI; without TCI in any, "all"."""


@dataclass
class ProfileDemos:
    """Per selected episode: its file, times t (T_i,) in seconds, BMEs (T_i, 3, 3), mean TCI (or None)."""

    files: list[Path]
    t: list[np.ndarray]
    bme: list[np.ndarray]
    mean_tci: list[float | None]
    robot: str | None
    kind: str
    source: str = "qpos"
    shift: int = 0
    objective: str = "bme"
    selection: str = ""  # how the episodes were chosen, in words (for the summary and the CLI)

    def flat(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self.t), np.concatenate(self.bme)

    def padded(self) -> tuple[np.ndarray, np.ndarray]:
        """(D, T_max) times and (D, T_max, 3, 3) BMEs, shorter episodes held at their last step (plots)."""
        n = max(len(t) for t in self.t)
        pad = lambda a: np.concatenate([a, np.repeat(a[-1:], n - len(a), axis=0)])  # noqa: E731
        return np.stack([pad(t) for t in self.t]), np.stack([pad(x) for x in self.bme])


def _read(path: Path, source: str = "qpos") -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, float]:
    """(joints (T, 14) of `source`, stored BMEs or None, per-step TCI or None, fps) of one episode."""
    key = "/action" if source == "actions" else "/observations/qpos"
    try:
        with h5py.File(path, "r") as f:
            if key not in f:
                raise FileFormatError(f"{path} lacks {key} (ALOHA layout expected)")
            qpos = np.asarray(f[key], dtype=np.float64)
            if qpos.ndim != 2 or qpos.shape[1] != 14:
                raise FileFormatError(f"{path}: {key} has shape {qpos.shape}; expected (T, 14)")
            bme = np.asarray(f["/observations/bme"], dtype=np.float64) if "/observations/bme" in f else None
            tci = np.asarray(f["/observations/tci"], dtype=np.float64) if "/observations/tci" in f else None
            fps = float(f.attrs.get("fps", 10.0))
    except OSError as err:
        raise FileFormatError(f"{path} is not a readable HDF5 file ({err})") from err
    return qpos, bme, tci, fps


Row = tuple[np.ndarray, np.ndarray | None, np.ndarray | None, float]


def _episode_reader(
    folder: str | Path, source: str, format: str | None
) -> tuple[list[Path], Callable[[int], Row]]:
    """(names, read(i) -> row as `_read` gives it) of the episodes under `folder`: native 10 Hz HDF5
    files are read one by one; other recordings through `manidp.data.formats` at 10 Hz."""
    from manidp.data.formats import detect_format, hdf5_at_policy_rate, load_recorded
    from manidp.data.recorded import POLICY_FPS

    fmt = format or detect_format(folder)
    if fmt == "hdf5" and Path(folder).is_dir() and hdf5_at_policy_rate(folder):
        files = episode_files(folder)
        return files, lambda i: _read(files[i], source)
    recorded = [r.downsample(POLICY_FPS) for r in load_recorded(folder, fmt)]
    names = [Path(f"{Path(r.source).name}#{i}") for i, r in enumerate(recorded)]

    def read(i: int) -> Row:
        r = recorded[i]
        joints = r.action if source == "actions" else r.qpos
        return np.asarray(joints, dtype=np.float64), r.bme, None, float(r.fps)

    return names, read


def default_selection(files: list[Path], tci: list[float | None]) -> tuple[str, str]:
    """(rule, description) when no selection is given: DEFAULT_SELECT where every episode carries
    TCI, "all" where none does (real recordings; see the module docstring); FileFormatError when
    only some do (a folder mixing two sources)."""
    missing = [files[i].name for i, v in enumerate(tci) if v is None]
    if not missing:
        k = min(int(DEFAULT_SELECT.partition(":")[2]), len(files))
        return DEFAULT_SELECT, f"{DEFAULT_SELECT}: the {k} of {len(files)} episodes with the highest mean TCI"
    if len(missing) == len(files):
        return "all", f"no TCI in the data: using all {len(files)} episodes"
    raise FileFormatError(
        f"{len(missing)} of {len(files)} episodes carry no /observations/tci (e.g. {missing[:3]}) and the "
        f"others do; the default ({DEFAULT_SELECT} with TCI, all without) needs one or the other: pass "
        "--select all, --select first:K or --episodes"
    )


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
            "(use --select all, --select first:K or --episodes)"
        )
    order = np.argsort(-np.asarray(tci, dtype=np.float64), kind="stable")
    return sorted(int(i) for i in order[:k])


def load_profile_demos(
    folder: str | Path,
    robot: str | None = None,
    kind: str = "bam",
    select: str | None = None,
    episodes: list[str] | None = None,
    source: str | None = None,
    shift: int | None = None,
    format: str | None = None,
    objective: str = "bme",
) -> ProfileDemos:
    """Read and select the demonstrations. `folder` holds native episodes, ALOHA / X-Trainer
    recordings or a LeRobot dataset (`format` "hdf5" / "lerobot", default detected); recordings at
    another rate than 10 Hz are brought to it first. `select` "best-tci:K", "first:K" or "all";
    None: `default_selection` (best-tci:5 with TCI in every episode, all episodes without any).
    `episodes` (file names or stems in `folder`) overrides `select`. `source` "actions" computes
    the BMEs (kind "bam" or "brm") of /action with `robot` (required); "qpos" those of
    /observations/qpos with `robot`, or without it reads the files' /observations/bme. `shift`
    N >= 0 puts the BME of step i + N at time i / fps. None takes DEFAULT_SOURCE / DEFAULT_SHIFT;
    without `robot` the only BMEs there are the stored ones (of qpos), so source None then means
    "qpos". `objective` "torque_bme" computes the torque-aware ellipsoids instead (with `robot`,
    required)."""
    if kind not in ("bam", "brm"):
        raise InvalidInputError(f"kind must be 'bam' or 'brm', got {kind!r}")
    if objective not in OBJECTIVES:
        raise InvalidInputError(f"objective must be one of {list(OBJECTIVES)}, got {objective!r}")
    if objective != "bme" and robot is None:
        raise InvalidInputError(
            f"objective {objective!r} weights the joints by the robot's torque limits: pass robot= "
            "(e.g. 'aloha')"
        )
    if source is None:
        source = DEFAULT_SOURCE if robot is not None else "qpos"
    shift = DEFAULT_SHIFT if shift is None else shift
    if source not in SOURCES:
        raise InvalidInputError(f"source must be one of {SOURCES}, got {source!r}")
    if isinstance(shift, bool) or not isinstance(shift, int | np.integer) or shift < 0:
        raise InvalidInputError(f"shift must be an integer >= 0 (control steps), got {shift!r}")
    shift = int(shift)
    if source == "actions" and robot is None:
        raise InvalidInputError(
            "source 'actions' computes the BMEs of /action with the robot's kinematics: pass robot= "
            "(e.g. 'aloha'), or source='qpos' to use the stored /observations/bme"
        )
    files, read = _episode_reader(folder, source, format)
    if episodes:
        by_name = {f.name: i for i, f in enumerate(files)} | {f.stem: i for i, f in enumerate(files)}
        unknown = [e for e in episodes if e not in by_name]
        if unknown:
            raise InvalidInputError(f"episodes {unknown} are not in {folder}")
        rows = [read(by_name[e]) for e in episodes]
        chosen = [files[by_name[e]] for e in episodes]
        selection = f"the {len(episodes)} episodes named"
    else:
        rows_all = [read(i) for i in range(len(files))]
        mean_tci = [None if r[2] is None else float(r[2].mean()) for r in rows_all]
        if select is None:
            select, selection = default_selection(files, mean_tci)
        else:
            selection = select
        idx = select_episodes(files, select, mean_tci)
        rows, chosen = [rows_all[i] for i in idx], [files[i] for i in idx]
    arm = DualArm.named(robot) if robot is not None else None
    t, bme, tci = [], [], []
    for path, (qpos, stored, tci_steps, fps) in zip(chosen, rows, strict=True):
        if arm is not None:
            q = torch.from_numpy(qpos)
            if objective == "bme":
                stored = (arm.bam(q) if kind == "bam" else arm.brm(q)).numpy()
            else:
                stored = objective_ellipsoid(arm, q, kind, objective).numpy()
        elif stored is None:
            raise FileFormatError(f"{path} has no /observations/bme; pass robot= to compute it from qpos")
        if len(stored) <= shift:
            raise FileFormatError(f"{path} has {len(stored)} steps; shift {shift} needs more than {shift}")
        stored = stored[shift:]
        t.append(np.arange(len(stored)) / fps)
        bme.append(stored)
        tci.append(None if tci_steps is None else float(tci_steps.mean()))
    return ProfileDemos(chosen, t, bme, tci, robot, kind, source, shift, objective, selection)


def fit_expert_profile(demos: ProfileDemos, n_components: int = 5, reg: float = 1e-4) -> SPDGMM:
    """SPD-GMM over all (t, BME) pairs, with metadata naming the robot, kind and episodes."""
    t, x = demos.flat()
    model = SPDGMM(n_components, reg=reg).fit(t, x)
    model.metadata = {
        "robot": demos.robot,
        "kind": demos.kind,
        "source": demos.source,
        "shift": demos.shift,
        "objective": demos.objective,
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
    select: str | None = None,
    episodes: list[str] | None = None,
    n_components: int = 5,
    reg: float = 1e-4,
    source: str | None = None,
    shift: int | None = None,
    format: str | None = None,
    objective: str = "bme",
) -> tuple[SPDGMM, ProfileDemos, dict]:
    """Select the demonstrations of `folder`, fit the expert profile and score its reproduction
    (`manidp fit-bme --data`, `manidp bench`): (model, demos, summary) with the summary naming
    the selection, the episodes, their mean TCI, the sample count, the EM iterations and the MRA per
    demonstration (mean and population std)."""
    demos = load_profile_demos(folder, robot, kind, select, episodes, source, shift, format, objective)
    model = fit_expert_profile(demos, n_components, reg)
    per_demo = reproduction_mra(model, demos)
    summary = {
        "kind": kind,
        "robot": robot,
        "source": demos.source,
        "shift": demos.shift,
        "objective": objective,
        "selection": demos.selection,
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
