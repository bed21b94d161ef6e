"""Camera streams as video files (PyAV): LeRobot datasets keep their frames in mp4 files, several
episodes one after another in one file (v3.0) or one file per episode (v2.1)."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

from manidp.errors import FileFormatError, ShapeError
from manidp.utils.io import atomic_path

CODECS = (
    "libx264",
    "libsvtav1",
    "mpeg4",
)  # the first one available is used (LeRobot writes AV1; H.264 is faster here)


def pick_codec(preferred: str | None = None) -> str:
    import av

    names = (preferred,) if preferred else CODECS
    for name in names:
        if name in av.codecs_available:
            return name
    raise FileFormatError(f"none of the video codecs {list(names)} is available in this PyAV build")


def encode_video(path: str | Path, frames: np.ndarray, fps: float, codec: str | None = None) -> Path:
    """frames (T, H, W, 3) uint8 -> a yuv420p video at `fps` (atomic). H and W must be even."""
    import av

    frames = np.asarray(frames)
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise ShapeError(f"frames must be (T, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
    if frames.shape[1] % 2 or frames.shape[2] % 2:
        raise ShapeError(f"yuv420p video needs even frame sizes, got {frames.shape[1]}x{frames.shape[2]}")
    name = pick_codec(codec)
    with atomic_path(path) as tmp, av.open(str(tmp), mode="w", format="mp4") as out:
        stream = out.add_stream(name, rate=Fraction(fps).limit_denominator(1000))
        stream.width, stream.height, stream.pix_fmt = frames.shape[2], frames.shape[1], "yuv420p"
        if name == "libx264":
            stream.options = {"crf": "10", "g": "2"}
        elif name == "libsvtav1":
            stream.options = {"crf": "20", "g": "2", "preset": "12"}
        else:
            stream.options = {"qscale": "2", "g": "2"}
        for t, frame in enumerate(frames):
            vf = av.VideoFrame.from_ndarray(frame, format="rgb24")
            vf.pts = t
            out.mux(stream.encode(vf))
        out.mux(stream.encode(None))
    return Path(path)


def decode_video(path: str | Path, start: float = 0.0, stop: float | None = None) -> np.ndarray:
    """Frames (n, H, W, 3) uint8 whose timestamps t [s] satisfy start <= t < stop (a half-frame
    tolerance at both ends)."""
    import av

    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"no video file at {path}")
    frames = []
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            half = 0.5 / float(stream.average_rate or 30)
            for frame in container.decode(stream):
                t = float(frame.time) if frame.time is not None else 0.0
                if t < start - half:
                    continue
                if stop is not None and t >= stop - half:
                    break
                frames.append(frame.to_ndarray(format="rgb24"))
    except (av.error.FFmpegError, IndexError) as err:
        raise FileFormatError(f"{path} is not a readable video ({err})") from err
    if not frames:
        raise FileFormatError(f"{path} holds no frames between {start} s and {stop} s")
    return np.stack(frames)
