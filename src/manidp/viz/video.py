"""Writing rollout videos (mp4 through imageio's ffmpeg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from manidp.utils.io import atomic_path


def write_video(path: str | Path, frames: np.ndarray, fps: int = 10) -> Path:
    """frames (T, H, W, 3) uint8 -> an H.264 mp4 at `fps` (atomic)."""
    import imageio.v2 as imageio

    frames = np.asarray(frames, dtype=np.uint8)
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be (T, H, W, 3) uint8, got shape {frames.shape}")
    with atomic_path(path) as tmp:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", macro_block_size=1, format="FFMPEG") as writer:
            for frame in frames:
                writer.append_data(frame)
    return Path(path)
