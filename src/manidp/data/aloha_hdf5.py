"""ALOHA / DOBOT X-Trainer HDF5 episodes as their recorders write them (one file per episode).

    /observations/qpos (T, 14)   /observations/qvel (T, 14)   /observations/effort (T, 14), optional
    /action (T, 14)              /base_action (T, 2), optional (mobile ALOHA)
    /observations/images/<camera>  raw (T, H, W, 3) uint8, or JPEG bytes padded to a fixed length
                                   (T, L) uint8 when the root attribute `compress` is true, with
                                   /compress_len (n_cameras, T) the real lengths
    attributes: `sim` (bool), `compress` (bool); no rate is stored: the recorders run at 50 Hz.

X-Trainer quirks handled here: its qvel is a copy of qpos (then qvel is recomputed by finite
differences) and its gripper qpos is the commanded value (nothing to undo). A qvel computed here (a
copy of qpos, or none in the file) or marked so in the file (root attribute `qvel_derived`) comes
with `attrs["qvel_derived"] = True`: the LeRobot writer leaves it out, the HDF5 writer keeps the mark,
so no converter passes a derived qvel off as recorded. The native episodes of
this package use the same layout with an `fps` attribute and BMEs; both are read by `read_aloha_hdf5`.
"""

from __future__ import annotations

import io
from pathlib import Path

import h5py
import numpy as np

from manidp.data.episodes import QVEL_DERIVED, fps_attribute
from manidp.data.recorded import RecordedEpisode
from manidp.errors import FileFormatError

RECORDER_FPS = 50.0
IMAGES = "/observations/images"


def read_aloha_hdf5(
    path: str | Path,
    cameras: tuple[str, ...] | None = (),
    camera_map: dict[str, str] | None = None,
    fps: float | None = None,
    bgr_jpeg: bool = True,
) -> RecordedEpisode:
    """Read one episode file.

    cameras: names (after `camera_map`) to load; None loads every camera, () none.
    camera_map: recorder name -> name used here, e.g. {"cam_high": "top"}.
    fps: the recording rate; default the file's `fps` attribute, else the recorders' 50 Hz.
    bgr_jpeg: ALOHA's recorder encodes frames with OpenCV, which reads arrays as BGR, and its
        readers decode with OpenCV: the channel order is reversed after decoding here (with
        Pillow) so that frames equal what those readers return.
    """
    path = Path(path)
    camera_map = dict(camera_map or {})
    try:
        with h5py.File(path, "r") as f:
            missing = [k for k in ("/observations/qpos", "/action") if k not in f]
            if missing:
                raise FileFormatError(f"{path} lacks the dataset(s) {missing} (ALOHA layout expected)")
            qpos = _read(f, path, "/observations/qpos")
            action = _read(f, path, "/action")
            qvel = _read(f, path, "/observations/qvel") if "/observations/qvel" in f else None
            attrs = {k: _plain(v) for k, v in f.attrs.items()}
            derived = bool(attrs.get(QVEL_DERIVED, False))
            if qvel is not None and qvel.shape == qpos.shape and np.array_equal(qvel, qpos):
                qvel = None  # X-Trainer writes qpos into qvel
            rate = float(fps) if fps is not None else fps_attribute(f, path, RECORDER_FPS)
            if qvel is None and len(qpos) > 1:
                qvel, derived = np.gradient(qpos, 1.0 / rate, axis=0), True
            attrs.pop(QVEL_DERIVED, None)
            if derived:
                attrs[QVEL_DERIVED] = True
            recorded = {
                name: _read(f, path, key) if key in f else None
                for name, key in (
                    ("effort", "/observations/effort"),
                    ("base_action", "/base_action"),
                    ("object_state", "/observations/object_state"),
                    ("bme", "/observations/bme"),
                )
            }
            names = sorted(f[IMAGES].keys()) if IMAGES in f else []
            mapped = {camera_map.get(n, n): n for n in names}
            unknown = [c for c in camera_map if c not in names]
            if unknown:
                raise FileFormatError(f"{path}: camera_map names {unknown}, but its cameras are {names}")
            wanted = list(mapped) if cameras is None else list(cameras)
            absent = [c for c in wanted if c not in mapped]
            if absent:
                raise FileFormatError(
                    f"{path} has no camera(s) {absent}; its cameras are {sorted(mapped)}"
                    + (f" (mapped from {names})" if camera_map else "")
                )
            compressed = bool(f.attrs.get("compress", False))
            images = {c: _frames(f, path, mapped[c], len(qpos), compressed, bgr_jpeg) for c in wanted}
    except OSError as err:
        raise FileFormatError(f"{path} is not a readable HDF5 file ({err})") from err
    return RecordedEpisode(
        qpos=qpos,
        action=action,
        fps=rate,
        source=str(path),
        qvel=qvel,
        images=images,
        attrs=attrs,
        **recorded,
    )


def _read(f: h5py.File, path: Path, key: str) -> np.ndarray:
    data = f[key]
    if not isinstance(data, h5py.Dataset):
        raise FileFormatError(f"{path}: {key} is a group, expected an array")
    try:
        return np.asarray(data, dtype=np.float64)
    except (OSError, ValueError, TypeError) as err:
        raise FileFormatError(f"{path}: {key} cannot be read as numbers ({err})") from err


def _frames(f: h5py.File, path: Path, name: str, steps: int, compressed: bool, bgr: bool) -> np.ndarray:
    key = f"{IMAGES}/{name}"
    try:
        data = np.asarray(f[key])
    except OSError as err:
        raise FileFormatError(f"{path}: {key} cannot be read ({err})") from err
    if len(data) != steps:
        raise FileFormatError(f"{path}: {key} has {len(data)} frames, qpos has {steps} steps")
    if not compressed:
        if data.dtype != np.uint8 or data.ndim != 4 or data.shape[-1] != 3:
            raise FileFormatError(
                f"{path}: {key} must be ({steps}, H, W, 3) uint8, got {data.shape} {data.dtype}"
            )
        return data
    if data.dtype != np.uint8 or data.ndim != 2:
        raise FileFormatError(
            f"{path}: {key} must hold padded JPEG bytes ({steps}, L) uint8 (compress=True), got {data.shape}"
        )
    from PIL import Image, UnidentifiedImageError

    frames = []
    for t, buf in enumerate(data):
        try:
            img = np.asarray(Image.open(io.BytesIO(buf.tobytes())).convert("RGB"))
        except (UnidentifiedImageError, OSError, SyntaxError) as err:
            raise FileFormatError(f"{path}: {key} frame {t} is not a decodable JPEG ({err})") from err
        frames.append(img[..., ::-1] if bgr else img)
    shapes = {fr.shape for fr in frames}
    if len(shapes) > 1:
        raise FileFormatError(f"{path}: {key} frames differ in size: {sorted(shapes)}")
    return np.ascontiguousarray(np.stack(frames))


def _plain(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value
