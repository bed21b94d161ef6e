"""One entry point for every data format a bimanual robot owner has: `load_recorded(path)` detects
the format (or takes it by name) and returns the episodes at the recording rate;
`load_training_episodes` brings them to the policy rate with BMEs, ready for `EpisodeWindows`.

    hdf5     a folder of HDF5 episodes (or one file): the native episodes of `manidp demos`, and
             ALOHA / X-Trainer recordings (see `manidp.data.aloha_hdf5`)
    lerobot  a LeRobot dataset folder, v2.1 or v3.0 (see `manidp.data.lerobot`)
"""

from __future__ import annotations

from pathlib import Path

from manidp.data.aloha_hdf5 import fps_attribute, read_aloha_hdf5
from manidp.data.dataset import Episode
from manidp.data.layout import check_layout, layout_width
from manidp.data.lerobot import ACTION, STATE, is_lerobot_dataset, read_lerobot
from manidp.data.recorded import POLICY_FPS, RecordedEpisode
from manidp.errors import FileFormatError, InvalidInputError

FORMATS = ("hdf5", "lerobot")


def detect_format(path: str | Path) -> str:
    path = Path(path)
    if not path.exists():
        raise FileFormatError(
            f"{path} does not exist: expected a folder of .hdf5 episodes or a LeRobot dataset"
        )
    if path.is_dir() and is_lerobot_dataset(path):
        return "lerobot"
    if path.is_file() and path.suffix in (".hdf5", ".h5"):
        return "hdf5"
    if path.is_dir() and hdf5_files(path, required=False):
        return "hdf5"
    raise FileFormatError(
        f"{path} is neither a folder of .hdf5 episodes nor a LeRobot dataset (no meta/info.json)"
    )


def hdf5_files(folder: Path, required: bool = True) -> list[Path]:
    """The episode files of a folder in name order; hidden files (a writer's temporaries) are skipped."""
    files = sorted(p for p in folder.iterdir() if p.suffix in (".hdf5", ".h5") and not p.name.startswith("."))
    if required and not files:
        raise FileFormatError(f"no .hdf5 episodes in {folder}")
    return files


def hdf5_at_policy_rate(folder: str | Path, policy_fps: float = POLICY_FPS) -> bool:
    """Whether every episode file of `folder` says (its `fps` attribute) it was recorded at the
    policy rate: the native episodes `manidp demos` writes. ALOHA / X-Trainer recorders write no
    `fps` (they record at 50 Hz), so their folders answer False."""
    import h5py

    files = hdf5_files(Path(folder))
    try:
        for f in files:
            with h5py.File(f, "r") as h:
                if "fps" not in h.attrs or fps_attribute(h, f) != policy_fps:
                    return False
    except OSError as err:
        raise FileFormatError(f"{f} is not a readable HDF5 file ({err})") from err
    return True


def load_recorded(
    path: str | Path,
    format: str | None = None,
    cameras: tuple[str, ...] | None = (),
    camera_map: dict[str, str] | None = None,
    fps: float | None = None,
    robot: str | None = None,
) -> list[RecordedEpisode]:
    """Every episode under `path` at its recording rate. `fps` overrides the recording rate of HDF5
    files (default: their `fps` attribute, else ALOHA's 50 Hz). State and action must have the
    14-value layout of `robot` (`manidp.data.layout`; default ALOHA's), checked as each is read."""
    fmt = format or detect_format(path)
    if fmt not in FORMATS:
        raise InvalidInputError(f"format must be one of {list(FORMATS)}, got {fmt!r}")
    path = Path(path)
    layout_width(robot)  # an unknown robot is refused before any file is read
    if fmt == "lerobot":
        if fps is not None:
            raise InvalidInputError("fps= applies to HDF5 files; a LeRobot dataset states its own rate")
        episodes = read_lerobot(path, cameras=cameras, camera_map=camera_map)
        for e in episodes:
            check_layout(e.source, {STATE: e.qpos, ACTION: e.action}, robot)
        return episodes
    files = [path] if path.is_file() else hdf5_files(path)
    episodes = []
    for f in files:
        e = read_aloha_hdf5(f, cameras=cameras, camera_map=camera_map, fps=fps)
        check_layout(f, {"/observations/qpos": e.qpos, "/action": e.action}, robot)
        episodes.append(e)
    return episodes


def load_training_episodes(
    path: str | Path,
    format: str | None = None,
    robot: str | None = None,
    kind: str = "bam",
    cameras: tuple[str, ...] = (),
    camera_map: dict[str, str] | None = None,
    fps: float | None = None,
    policy_fps: float = POLICY_FPS,
) -> list[Episode]:
    """Episodes at the policy rate (10 Hz) with BMEs (computed on `robot` where missing)."""
    recorded = load_recorded(path, format, cameras, camera_map, fps, robot)
    return [r.downsample(policy_fps).to_episode(robot, kind) for r in recorded]
