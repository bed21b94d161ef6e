"""Training windows over a folder of HDF5 episodes in the ALOHA layout.

Each sample is one window of `horizon` consecutive steps of an episode, as in Chi et al.'s
sequence sampler: windows start from `n_obs_steps - 1` steps before the episode's first step to
`n_action_steps - 1` steps past its last full window, and indices outside the episode repeat the
first or last step (edge padding). A sample holds the first `n_obs_steps` observations of the
window and all `horizon` actions.

Episodes are split into training and validation sets by episode (never by window), with a seed.
Files without `/observations/bme` get it computed from `/observations/qpos` with `manidp.robot`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import torch

from manidp.data.layout import check_layout
from manidp.errors import FileFormatError, InvalidInputError, ShapeError
from manidp.robot.dual_arm import DualArm
from manidp.spd.functions import logm
from manidp.spd.mandel import mandel

OBS_KEYS = ("qpos", "bme_log", "object_state")
MAX_ABS = 1e6
"""Largest magnitude accepted in qpos / action / object_state / bme: larger values (corrupt or
unit-less data) overflow the float32 network's losses into inf / NaN."""


@dataclass
class Episode:
    """Arrays of one episode (T steps): qpos, action (T, 14), object_state (T, k), bme (T, 3, 3),
    images: camera -> (T, H, W, 3) uint8 (only the cameras asked for)."""

    path: Path
    qpos: np.ndarray
    action: np.ndarray
    object_state: np.ndarray
    bme: np.ndarray
    images: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.action)


def bme_features(bme: np.ndarray) -> np.ndarray:
    """The BME observation: Mandel vector of its matrix log at identity, (..., 3, 3) -> (..., 6)."""
    return mandel(logm(torch.as_tensor(bme, dtype=torch.float64))).numpy()


def load_episode(
    path: str | Path, robot: str | None = None, kind: str = "bam", cameras: tuple[str, ...] = ()
) -> Episode:
    """Read one episode; `robot` (e.g. "aloha") is needed only when the file lacks /observations/bme
    (qpos and action must have its 14-value layout, `manidp.data.layout`; without it, ALOHA's).
    `cameras` are read from /observations/images/<camera> as raw (T, H, W, 3) uint8 frames."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            missing = [k for k in ("/observations/qpos", "/action") if k not in f]
            if missing:
                raise FileFormatError(f"{path} lacks the dataset(s) {missing} (ALOHA layout expected)")
            qpos = np.asarray(f["/observations/qpos"], dtype=np.float64)
            action = np.asarray(f["/action"], dtype=np.float64)
            obj_key = "/observations/object_state"
            obj = np.asarray(f[obj_key], dtype=np.float64) if obj_key in f else np.zeros((len(qpos), 0))
            bme = np.asarray(f["/observations/bme"], dtype=np.float64) if "/observations/bme" in f else None
            images = {c: _read_images(f, path, c, len(qpos)) for c in cameras}
    except OSError as err:
        raise FileFormatError(f"{path} is not a readable HDF5 file ({err})") from err
    for key, value in (
        ("/observations/qpos", qpos),
        ("/action", action),
        ("/observations/object_state", obj),
    ):
        _check_array(path, key, value, 2)
    check_layout(path, {"/observations/qpos": qpos, "/action": action}, robot)
    if len(qpos) != len(action) or len(obj) != len(qpos) or len(qpos) == 0:
        raise FileFormatError(
            f"{path}: qpos, action and object_state must have the same number of steps (> 0), got "
            f"{len(qpos)}, {len(action)} and {len(obj)}"
        )
    if bme is None:
        if robot is None:
            raise FileFormatError(f"{path} has no /observations/bme; pass robot= to compute it from qpos")
        arm = DualArm.named(robot)
        q = torch.from_numpy(qpos)
        try:
            bme = (arm.bam(q) if kind == "bam" else arm.brm(q)).numpy()
        except ShapeError as err:
            raise FileFormatError(f"{path}: /observations/qpos does not fit robot {robot!r} ({err})") from err
        key = f"the {kind.upper()} computed from /observations/qpos"
    else:
        key = "/observations/bme"
    _check_array(path, key, bme, 3)
    if bme.shape != (len(qpos), 3, 3):
        raise FileFormatError(f"{path}: {key} must be ({len(qpos)}, 3, 3), got {bme.shape}")
    sym = 0.5 * (bme + np.swapaxes(bme, -1, -2))
    eig_min = np.linalg.eigvalsh(sym).min(axis=-1)
    if not (eig_min > 0).all():
        step = int(np.flatnonzero(~(eig_min > 0))[0])
        raise FileFormatError(f"{path}: {key} at step {step} is not positive-definite")
    return Episode(path, qpos, action, obj, bme, images)


def _check_array(path: Path, key: str, value: np.ndarray, ndim: int) -> None:
    """A finite array of `ndim` dimensions with magnitudes up to MAX_ABS, or FileFormatError."""
    if value.ndim != ndim:
        raise FileFormatError(f"{path}: {key} must have {ndim} dimensions, got shape {value.shape}")
    finite = np.isfinite(value)
    if not finite.all():
        step = int(np.argwhere(~finite)[0][0])
        raise FileFormatError(f"{path}: {key} holds NaN or inf (first at step {step})")
    if value.size and np.abs(value).max() > MAX_ABS:
        step = int(np.argwhere(np.abs(value) > MAX_ABS)[0][0])
        raise FileFormatError(f"{path}: {key} holds values beyond +-{MAX_ABS:g} (first at step {step})")


def check_widths(episodes: list[Episode], action_dim: int | None = None) -> None:
    """All episodes have the same qpos / object_state widths and `action_dim` actions (when given,
    else the first episode's); FileFormatError names the first file that differs."""
    if not episodes:
        return
    first = episodes[0]
    want = {
        "/observations/qpos": first.qpos.shape[1],
        "/action": action_dim if action_dim is not None else first.action.shape[1],
        "/observations/object_state": first.object_state.shape[1],
    }
    for ep in episodes:
        have = {
            "/observations/qpos": ep.qpos,
            "/action": ep.action,
            "/observations/object_state": ep.object_state,
        }
        for key, width in want.items():
            if have[key].shape[1] != width:
                raise FileFormatError(
                    f"{ep.path}: {key} has {have[key].shape[1]} values per step, expected {width} "
                    f"(as in {first.path.name if key != '/action' or action_dim is None else 'the policy'})"
                )


def _read_images(f: h5py.File, path: Path, camera: str, steps: int) -> np.ndarray:
    key = f"/observations/images/{camera}"
    if key not in f:
        have = sorted(f["/observations/images"].keys()) if "/observations/images" in f else []
        raise FileFormatError(f"{path} has no {key}; its cameras are {have}")
    if f.attrs.get("compress", False):
        raise FileFormatError(
            f"{path} stores JPEG-compressed images; raw (T, H, W, 3) uint8 frames are supported"
        )
    frames = np.asarray(f[key])
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) != steps:
        raise FileFormatError(
            f"{path}: {key} must be ({steps}, H, W, 3) uint8, got {frames.shape} {frames.dtype}"
        )
    return frames


class EpisodeWindows(torch.utils.data.Dataset):
    """Windows over episodes: items are dicts of float32 tensors
    obs/qpos (n_obs, 14), obs/bme_log (n_obs, 6), obs/object_state (n_obs, k), action (horizon, 14),
    and obs/images/<camera> (n_obs, H, W, 3) uint8 for the episodes' loaded cameras."""

    def __init__(
        self, episodes: list[Episode], horizon: int = 16, n_obs_steps: int = 2, n_action_steps: int = 8
    ) -> None:
        if not episodes:
            raise InvalidInputError("no episodes given")
        if not 1 <= n_obs_steps <= horizon or not 1 <= n_action_steps <= horizon:
            raise InvalidInputError(
                f"need 1 <= n_obs_steps, n_action_steps <= horizon, got {n_obs_steps}, "
                f"{n_action_steps}, {horizon}"
            )
        self.episodes, self.horizon, self.n_obs = episodes, horizon, n_obs_steps
        pad_before, pad_after = n_obs_steps - 1, n_action_steps - 1
        self.index: list[tuple[int, int]] = []
        for e, ep in enumerate(episodes):
            last = len(ep) - horizon + pad_after
            self.index += [(e, start) for start in range(-pad_before, max(last, -pad_before) + 1)]
        self.features = [
            {
                "qpos": ep.qpos,
                "bme_log": bme_features(ep.bme),
                "object_state": ep.object_state,
                "action": ep.action,
            }
            for ep in episodes
        ]

    def __len__(self) -> int:
        return len(self.index)

    def window(self, e: int, start: int) -> np.ndarray:
        return np.clip(np.arange(start, start + self.horizon), 0, len(self.episodes[e]) - 1)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        e, start = self.index[i]
        idx = self.window(e, start)
        f = self.features[e]
        item = {f"obs/{k}": torch.as_tensor(f[k][idx[: self.n_obs]], dtype=torch.float32) for k in OBS_KEYS}
        for cam, frames in self.episodes[e].images.items():
            item[f"obs/images/{cam}"] = torch.from_numpy(frames[idx[: self.n_obs]])
        item["action"] = torch.as_tensor(f["action"][idx], dtype=torch.float32)
        return item


def episode_files(folder: str | Path) -> list[Path]:
    """The episode files of a folder: its non-hidden `*.hdf5` files, sorted. Hidden files (the
    `.episode_*.tmp.hdf5` a killed writer leaves behind) are never episodes."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileFormatError(f"{folder} is not a folder of .hdf5 episodes")
    files = sorted(p for p in folder.glob("*.hdf5") if not p.name.startswith(".") and p.is_file())
    if not files:
        raise FileFormatError(f"no .hdf5 episodes in {folder}")
    return files


def split_episodes(
    files: list[Path], val_fraction: float = 0.1, seed: int = 0
) -> tuple[list[Path], list[Path]]:
    """Deterministic split by episode: (train, validation); validation gets at least one episode when
    there are two or more."""
    if not 0.0 <= val_fraction < 1.0:
        raise InvalidInputError(f"val_fraction must lie in [0, 1), got {val_fraction}")
    order = np.random.default_rng(seed).permutation(len(files))
    at_least = 1 if len(files) > 1 and val_fraction > 0 else 0
    n_val = min(len(files) - 1, max(at_least, round(val_fraction * len(files))))
    val = sorted(files[i] for i in order[:n_val])
    train = sorted(files[i] for i in order[n_val:])
    return train, val
