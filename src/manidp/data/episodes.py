"""Episode files in the ALOHA HDF5 layout (one file per episode).

/observations/qpos   (T, 14)  [left joints 1..6, left gripper, right joints 1..6, right gripper]
/observations/qvel   (T, 14)
/action              (T, 14)
attributes: fps and free-form metadata (task, seed, ...)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from manidp.errors import FileFormatError, ShapeError
from manidp.utils.io import write_atomic

QPOS_KEY = "/observations/qpos"
QVEL_DERIVED = "qvel_derived"
"""Root attribute (True) of a file whose /observations/qvel is finite differences of qpos, not recorded."""


def write_episode(
    path: str | Path,
    qpos: np.ndarray,
    *,
    qvel: np.ndarray | None = None,
    action: np.ndarray | None = None,
    fps: float = 10.0,
    attrs: dict[str, Any] | None = None,
    extra: dict[str, np.ndarray] | None = None,
) -> Path:
    """Write one episode (atomic). `extra` maps further dataset paths (e.g. '/observations/bme') to arrays.
    Without `qvel`, /observations/qvel holds finite differences of qpos (ALOHA's readers need one),
    marked by the root attribute `qvel_derived`."""
    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.ndim != 2:
        raise ShapeError(f"qpos must be (T, n), got shape {qpos.shape}")
    attrs = dict(attrs or {})
    if qvel is None:
        attrs[QVEL_DERIVED] = True
    qvel = np.gradient(qpos, 1.0 / fps, axis=0) if qvel is None else np.asarray(qvel, dtype=np.float64)
    action = qpos if action is None else np.asarray(action, dtype=np.float64)

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            f.create_dataset(QPOS_KEY, data=qpos)
            f.create_dataset("/observations/qvel", data=qvel)
            f.create_dataset("/action", data=action)
            for key, value in (extra or {}).items():
                f.create_dataset(key, data=value)
            f.attrs["fps"] = fps
            for key, value in attrs.items():
                f.attrs[key] = value

    return write_atomic(path, write)


def fps_attribute(f: h5py.File, path: str | Path, default: float | None = None) -> float:
    """The file's `fps` attribute (recording rate, Hz) as a positive number; `default` when it has
    none. FileFormatError names the file when it holds anything else (text, an array, 0)."""
    if "fps" not in f.attrs:
        if default is None:
            raise FileFormatError(f"{path} has no 'fps' attribute (the recording rate in Hz)")
        return default
    value = _plain(f.attrs["fps"])
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not (np.isfinite(value) and value > 0)
    ):
        raise FileFormatError(
            f"{path}: the attribute 'fps' must be a positive number (the recording rate in Hz), got {value!r}"
        )
    return float(value)


def read_qpos(path: str | Path) -> tuple[np.ndarray, float]:
    """(qpos (T, n), fps) of an episode; fps defaults to 10 when the file does not say."""
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"no episode file at {path}")
    try:
        with h5py.File(path, "r") as f:
            if QPOS_KEY not in f:
                raise FileFormatError(f"{path} lacks the dataset {QPOS_KEY!r} (ALOHA layout expected)")
            qpos = np.asarray(f[QPOS_KEY], dtype=np.float64)
            fps = fps_attribute(f, path, 10.0)
    except OSError as err:
        raise FileFormatError(f"{path} is not a readable HDF5 file ({err})") from err
    if qpos.ndim != 2 or not np.isfinite(qpos).all():
        raise FileFormatError(f"{path}: {QPOS_KEY} must be a finite (T, n) array, got shape {qpos.shape}")
    return qpos, fps


def synthetic_joint_trajectory(
    home: np.ndarray, steps: int = 100, seed: int = 0, amplitude: float = 0.35
) -> np.ndarray:
    """A smooth bimanual joint trajectory (steps, len(home)) around `home`: each joint follows a
    sum of two slow sinusoids with random phases (radians); grippers open and close once."""
    rng = np.random.default_rng(seed)
    home = np.asarray(home, dtype=np.float64)
    s = np.linspace(0.0, 1.0, steps)[:, None]
    freq = rng.uniform(0.5, 1.5, size=(2, home.shape[0]))
    phase = rng.uniform(0, 2 * np.pi, size=(2, home.shape[0]))
    wave = 0.6 * np.sin(2 * np.pi * freq[0] * s + phase[0]) + 0.4 * np.sin(np.pi * freq[1] * s + phase[1])
    q = home + amplitude * (wave - wave[:1])
    n = (home.shape[0] - 2) // 2
    for g in (n, 2 * n + 1):  # grippers in [0, 1]
        q[:, g] = 0.5 + 0.5 * np.cos(2 * np.pi * s[:, 0])
    return q


def read_actions_and_attrs(path: str | Path) -> tuple[np.ndarray, dict[str, Any]]:
    """(/action (T, 14), the file's attributes) of an episode, for replays."""
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"no episode file at {path}")
    try:
        with h5py.File(path, "r") as f:
            if "/action" not in f:
                raise FileFormatError(f"{path} lacks the dataset '/action' (ALOHA layout expected)")
            return np.asarray(f["/action"], dtype=np.float64), {k: _plain(v) for k, v in f.attrs.items()}
    except OSError as err:
        raise FileFormatError(f"{path} is not a readable HDF5 file ({err})") from err


def _plain(value: Any) -> Any:
    """HDF5 attribute -> a plain Python value."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value
