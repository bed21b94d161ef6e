"""LeRobot datasets v2.1 and v3.0 read with pyarrow (videos with PyAV), and written as v3.0, without
the `lerobot` package.

    meta/info.json         codebase_version, fps, features {key: {dtype, shape, names}}, data_path,
                           video_path, chunks_size
    v3.0: data/chunk-CCC/file-FFF.parquet           many episodes per file (rows carry
                                                    episode_index and the global index)
          meta/episodes/chunk-CCC/file-FFF.parquet  per episode: data/chunk_index, data/file_index,
                                                    dataset_from_index, dataset_to_index, and per
                                                    camera videos/<key>/{chunk_index, file_index,
                                                    from_timestamp, to_timestamp}
          videos/<key>/chunk-CCC/file-FFF.mp4       episodes one after another
    v2.1: data/chunk-CCC/episode_NNNNNN.parquet, meta/episodes.jsonl, meta/tasks.jsonl,
          videos/chunk-CCC/<key>/episode_NNNNNN.mp4

Keys used here: observation.state (qpos), action, observation.velocity (qvel), observation.effort,
observation.object_state and observation.bme (this package's, 9 values row-major), and the cameras
observation.images.<camera> (dtype video, or image bytes in the parquet file).

What `write_lerobot_v3` keeps where:
    data/...parquet               float32 values (what LeRobot's tools and policies see), plus
                                  timestamp (float32), frame_index, episode_index, index, task_index
    meta/manidp_float64.parquet   the float64 values, keyed by `index`: read by `read_lerobot` only
                                  where the float32 columns still equal them, ignored by LeRobot
                                  (and dropped by its edit / aggregate tools, which is safe)
    meta/episodes/...parquet      per episode: where its rows and frames are, and `stats/<feature>/
                                  <stat>` for every feature (`manidp.data.lerobot_stats`)
    meta/stats.json               the episodes' statistics merged; info.json: integer fps, robot_type,
                                  motor names (`names`)
So a manidp -> LeRobot -> manidp round trip is bit-exact; LeRobot itself sees float32 (about 7
significant digits) and lossy video frames.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from manidp.data.layout import motor_names
from manidp.data.lerobot_stats import as_lists, image_stats, merge_stats, numeric_stats
from manidp.data.recorded import RecordedEpisode
from manidp.data.video_io import decode_video, encode_video
from manidp.errors import FileFormatError, InvalidInputError
from manidp.utils.io import read_json

STATE, ACTION = "observation.state", "action"
OPTIONAL = {
    "qvel": "observation.velocity",
    "effort": "observation.effort",
    "object_state": "observation.object_state",
    "bme": "observation.bme",
}
IMAGE_PREFIX = "observation.images."
V3_DATA = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V3_VIDEO = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
V3_EPISODES = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DEFAULT_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")
FLOAT64_COPY = "meta/manidp_float64.parquet"


def is_lerobot_dataset(root: str | Path) -> bool:
    return (Path(root) / "meta" / "info.json").is_file()


def _read_info(root: Path) -> dict[str, Any]:
    """meta/info.json checked for what the reader uses: a JSON object with a v2.x / v3.0
    codebase_version, a positive `fps`, `features` mapping names to objects and an integer
    `chunks_size` (default 1000)."""
    where = f"{root}/meta/info.json"
    info = read_json(root / "meta" / "info.json", "LeRobot info")
    if not isinstance(info, dict):
        raise FileFormatError(f"{where} must hold a JSON object (LeRobot info), got {type(info).__name__}")
    version = str(info.get("codebase_version", ""))
    if not version.startswith(("v2", "v3")):
        raise FileFormatError(f"{where}: codebase_version {version!r} is not v2.x or v3.0")
    for key in ("fps", "features"):
        if key not in info:
            raise FileFormatError(f"{where} lacks the key {key!r}")
    fps = info["fps"]
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not (math.isfinite(fps) and fps > 0):
        raise FileFormatError(f"{where}: fps must be a positive number (frames per second), got {fps!r}")
    features = info["features"]
    if not isinstance(features, dict) or not all(isinstance(v, dict) for v in features.values()):
        raise FileFormatError(
            f"{where}: features must be an object mapping each feature name to {{dtype, shape, ...}}, "
            f"got {features!r:.80}"
        )
    chunks = info.setdefault("chunks_size", 1000)
    if isinstance(chunks, bool) or not isinstance(chunks, int) or chunks < 1:
        raise FileFormatError(f"{where}: chunks_size must be a positive integer, got {chunks!r}")
    return info


def _template(root: Path, info: dict[str, Any], key: str, default: str | None, **fields: Any) -> str:
    """info[key] (a path template such as data_path) filled with `fields`, or FileFormatError
    naming the template and the placeholders it may use."""
    template = info.get(key)
    if template is None:
        template = default
    expected = ", ".join("{" + f + "}" for f in fields)
    if not isinstance(template, str):
        raise FileFormatError(
            f"{root}/meta/info.json: {key} must be a path template using {expected}, got {template!r}"
        )
    try:
        return template.format(**fields)
    except (KeyError, IndexError, ValueError, AttributeError) as err:
        raise FileFormatError(
            f"{root}/meta/info.json: {key} {template!r} cannot be filled ({type(err).__name__}: {err}); "
            f"expected a template using only {expected}"
        ) from err


def _index(root: Path, m: dict[str, Any], key: str, ep: int) -> int:
    """An integer field of an episode's metadata row."""
    value = m.get(key)
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise FileFormatError(f"{root}: episode {ep}'s metadata {key!r} must be an integer, got {value!r}")
    return int(value)


def read_lerobot(
    root: str | Path,
    cameras: tuple[str, ...] | None = (),
    camera_map: dict[str, str] | None = None,
    episodes: list[int] | None = None,
    state_key: str = STATE,
    action_key: str = ACTION,
) -> list[RecordedEpisode]:
    """Episodes of a LeRobot dataset (v2.0, v2.1 or v3.0) at its recording rate.

    cameras: names (after `camera_map`, which maps the part after `observation.images.`) to load;
    None loads all, () none. episodes: which episode indices (default all).
    """
    import pyarrow.parquet as pq

    root = Path(root)
    info = _read_info(root)
    version = str(info.get("codebase_version", ""))
    features: dict[str, Any] = info["features"]
    for key in (state_key, action_key):
        if key not in features:
            raise FileFormatError(f"{root}: feature {key!r} missing; features are {sorted(features)}")
    camera_map = dict(camera_map or {})
    cams = {
        camera_map.get(k[len(IMAGE_PREFIX) :], k[len(IMAGE_PREFIX) :]): k
        for k in features
        if k.startswith(IMAGE_PREFIX)
    }
    wanted = list(cams) if cameras is None else list(cameras)
    absent = [c for c in wanted if c not in cams]
    if absent:
        raise FileFormatError(f"{root} has no camera(s) {absent}; its cameras are {sorted(cams)}")
    fps = float(info["fps"])
    table_cache: dict[Path, Any] = {}

    def table(path: Path):
        if path not in table_cache:
            if not path.is_file():
                raise FileFormatError(f"{root}: data file {path.relative_to(root)} is missing")
            try:
                table_cache[path] = pq.read_table(path)
            except Exception as err:  # pyarrow raises ArrowInvalid / OSError for corrupt files
                raise FileFormatError(f"{path} is not a readable parquet file ({err})") from err
        return table_cache[path]

    meta = _episodes_v3(root) if version.startswith("v3") else _episodes_v2(root, info)
    chosen = sorted(meta) if episodes is None else list(episodes)
    unknown = [e for e in chosen if e not in meta]
    if unknown:
        raise InvalidInputError(f"{root} has no episode(s) {unknown}; it holds {len(meta)} episodes")
    tasks = _tasks(root, version)
    exact = _Float64Copy.load(root) if version.startswith("v3") else None
    out = []
    for ep in chosen:
        m = meta[ep]
        if version.startswith("v3"):
            path = root / _template(
                root, info, "data_path", V3_DATA, chunk_index=_index(root, m, "data/chunk_index", ep),
                file_index=_index(root, m, "data/file_index", ep),
            )  # fmt: skip
        else:
            chunk = ep // info["chunks_size"]
            path = root / _template(root, info, "data_path", None, episode_chunk=chunk, episode_index=ep)
        rows = _episode_rows(table(path), ep, m, path)
        source = f"{root}#episode{ep}"
        keys = {name: key for name, key in OPTIONAL.items() if key in rows.column_names}
        keys.update(qpos=state_key, action=action_key)
        arrays = {name: _column(rows, key, path, ep, _width(features, key)) for name, key in keys.items()}
        if exact is not None:
            arrays.update(exact.episode(rows, {name: (key, arrays[name]) for name, key in keys.items()}))
        if "bme" in arrays:
            if arrays["bme"].shape[1] != 9:
                raise FileFormatError(
                    f"{path}: column {OPTIONAL['bme']!r} of episode {ep} has {arrays['bme'].shape[1]} "
                    "values per row, expected 9 (a 3x3 matrix, row-major)"
                )
            arrays["bme"] = arrays["bme"].reshape(-1, 3, 3)
        images = {}
        for cam in wanted:
            key = cams[cam]
            if features[key].get("dtype") == "video":
                images[cam] = _video_frames(root, info, version, key, ep, m, fps, rows.num_rows)
            else:
                images[cam] = _image_column(rows, key, path)
        task_index = rows.column("task_index")[0].as_py() if "task_index" in rows.column_names else None
        attrs = {"lerobot_episode_index": ep, "task": tasks.get(task_index, "")}
        if isinstance(info.get("robot_type"), str):
            attrs["robot_type"] = info["robot_type"]
        names = {name: _names(features.get(key)) for name, key in keys.items()}
        attrs["lerobot_names"] = {name: v for name, v in names.items() if v is not None}
        out.append(
            RecordedEpisode(
                fps=fps,
                source=source,
                images=images,
                attrs=attrs,
                **arrays,
            )
        )
    return out


class _Float64Copy:
    """The float64 values `write_lerobot_v3` keeps beside LeRobot's float32 columns
    (meta/manidp_float64.parquet, rows keyed by the global `index`). An episode takes them only
    where every stored float32 value equals the copy rounded to float32: rows that LeRobot's tools
    appended, re-indexed or edited since are read from the dataset's own columns."""

    def __init__(self, index: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        self.index, self.columns = index, columns

    @classmethod
    def load(cls, root: Path) -> _Float64Copy | None:
        import pyarrow.parquet as pq

        path = root / FLOAT64_COPY
        if not path.is_file():
            return None
        try:
            table = pq.read_table(path)
        except Exception as err:  # pyarrow raises ArrowInvalid / OSError for corrupt files
            raise FileFormatError(f"{path} is not a readable parquet file ({err})") from err
        if "index" not in table.column_names:
            raise FileFormatError(f"{path} lacks the column 'index'")
        index = table.column("index").to_numpy(zero_copy_only=False)
        order = np.argsort(index, kind="stable")
        columns = {}
        for key in table.column_names:
            if key != "index":
                columns[key] = _column(table, key, path, -1)[order]
        return cls(index[order], columns)

    def episode(self, rows, arrays: dict[str, tuple[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """name -> float64 values for the arrays (name -> (column, values read)) the copy matches."""
        if "index" not in rows.column_names or not len(self.index):
            return {}
        want = rows.column("index").to_numpy(zero_copy_only=False)
        pos = np.clip(np.searchsorted(self.index, want), 0, len(self.index) - 1)
        if not np.array_equal(self.index[pos], want):
            return {}
        out = {}
        for name, (key, stored) in arrays.items():
            copy = self.columns.get(key)
            if copy is None:
                continue
            copy = copy[pos]
            if copy.shape == stored.shape and np.array_equal(copy.astype(np.float32), stored):
                out[name] = copy
        return out


def _episodes_v3(root: Path) -> dict[int, dict[str, Any]]:
    import pyarrow.parquet as pq

    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        raise FileFormatError(f"{root}: no meta/episodes/chunk-*/file-*.parquet (LeRobot v3.0 expected)")
    meta = {}
    for f in files:
        try:
            rows = pq.read_table(f).to_pylist()
        except Exception as err:
            raise FileFormatError(f"{f} is not a readable parquet file ({err})") from err
        for row in rows:
            missing = [k for k in ("episode_index", "data/chunk_index", "data/file_index") if k not in row]
            if missing:
                raise FileFormatError(f"{f} lacks the column(s) {missing}")
            meta[int(row["episode_index"])] = row
    return meta


def _episodes_v2(root: Path, info: dict[str, Any]) -> dict[int, dict[str, Any]]:
    if "data_path" not in info:
        raise FileFormatError(f"{root}/meta/info.json lacks the key 'data_path'")
    path = root / "meta" / "episodes.jsonl"
    if not path.is_file():
        raise FileFormatError(f"{root}: no meta/episodes.jsonl (LeRobot v2.x expected)")
    meta = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                row = json.loads(line)
                meta[int(row["episode_index"])] = row
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
                raise FileFormatError(f"{path} line {n} is not an episode record ({err})") from err
    return meta


def _tasks(root: Path, version: str) -> dict[int, str]:
    if version.startswith("v3"):
        path = root / "meta" / "tasks.parquet"
        if not path.is_file():
            return {}
        import pyarrow.parquet as pq

        t = pq.read_table(path)
        if "task_index" not in t.column_names:
            return {}
        name = "task" if "task" in t.column_names else "__index_level_0__"
        if name not in t.column_names:
            return {}
        return dict(zip(t.column("task_index").to_pylist(), t.column(name).to_pylist(), strict=True))
    path = root / "meta" / "tasks.jsonl"
    if not path.is_file():
        return {}
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {int(r["task_index"]): str(r["task"]) for r in rows if "task_index" in r and "task" in r}


def _episode_rows(table, ep: int, m: dict[str, Any], path: Path):
    import pyarrow.compute as pc

    if "episode_index" in table.column_names:
        table = table.filter(pc.equal(table.column("episode_index"), ep))
    if "frame_index" in table.column_names:
        table = table.sort_by("frame_index")
    expected = m.get("length")
    if "dataset_from_index" in m and "dataset_to_index" in m:
        expected = int(m["dataset_to_index"]) - int(m["dataset_from_index"])
    if table.num_rows == 0 or (expected is not None and table.num_rows != int(expected)):
        raise FileFormatError(f"{path}: episode {ep} has {table.num_rows} rows, its metadata says {expected}")
    return table


def _column(table, key: str, path: Path, ep: int, declared: int | None = None) -> np.ndarray:
    """A numeric column of one episode's rows as (rows, width) float64. Every row must hold the
    same number of numbers: rows of other lengths are refused, never reshaped; the first row named
    is the first that differs from the width info.json `declared` (when it does), else from row 0."""
    import pyarrow as pa
    import pyarrow.compute as pc

    if key not in table.column_names:
        raise FileFormatError(f"{path} lacks the column {key!r}")
    col = table.column(key).combine_chunks()
    where = f"{path}: column {key!r} of episode {ep}"
    listed = (
        pa.types.is_fixed_size_list(col.type)
        or pa.types.is_list(col.type)
        or pa.types.is_large_list(col.type)
    )
    values = col.type.value_type if listed else col.type
    if not (pa.types.is_integer(values) or pa.types.is_floating(values) or pa.types.is_boolean(values)):
        raise FileFormatError(f"{where} holds {values} values, expected numbers")
    if col.null_count or (listed and col.flatten().null_count):
        raise FileFormatError(f"{where} has empty (null) cells, expected a number in every cell")
    if not listed:
        return col.to_numpy(zero_copy_only=False).astype(np.float64)[:, None]
    lengths = pc.list_value_length(col).to_numpy(zero_copy_only=False)
    if len(lengths) and (lengths != lengths[0]).any():
        if declared is not None and (lengths != declared).any():
            row = int(np.flatnonzero(lengths != declared)[0])
            than = f"info.json declares {declared}"
        else:
            row = int(np.flatnonzero(lengths != lengths[0])[0])
            than = f"row 0 has {lengths[0]}"
        raise FileFormatError(
            f"{where}: row {row} has {lengths[row]} values, {than}; every row must hold the same number "
            "of values"
        )
    flat = col.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
    return flat.reshape(len(col), -1)


def _width(features: dict[str, Any], key: str) -> int | None:
    """The values per row a feature declares (its shape [n]), or None when it declares no such."""
    shape = (features.get(key) or {}).get("shape")
    if isinstance(shape, list) and len(shape) == 1 and isinstance(shape[0], int) and shape[0] > 0:
        return shape[0]
    return None


def _image_column(table, key: str, path: Path) -> np.ndarray:
    from PIL import Image

    frames = []
    for t, cell in enumerate(table.column(key).to_pylist()):
        data = cell.get("bytes") if isinstance(cell, dict) else cell
        if not data:
            raise FileFormatError(f"{path}: {key} frame {t} holds no image bytes")
        frames.append(np.asarray(Image.open(io.BytesIO(data)).convert("RGB")))
    return np.stack(frames)


def _video_frames(
    root: Path, info: dict, version: str, key: str, ep: int, m: dict, fps: float, steps: int
) -> np.ndarray:
    if version.startswith("v3"):
        try:
            chunk, file = int(m[f"videos/{key}/chunk_index"]), int(m[f"videos/{key}/file_index"])
            start, stop = float(m[f"videos/{key}/from_timestamp"]), float(m[f"videos/{key}/to_timestamp"])
        except KeyError as err:
            raise FileFormatError(f"{root}: episode {ep} lacks the video column {err.args[0]!r}") from err
        path = root / _template(
            root, info, "video_path", V3_VIDEO, video_key=key, chunk_index=chunk, file_index=file
        )
    else:
        chunk = ep // info["chunks_size"]
        path = root / _template(
            root, info, "video_path", None, episode_chunk=chunk, video_key=key, episode_index=ep
        )
        start, stop = 0.0, None
    frames = decode_video(path, start, stop)
    if len(frames) < steps:
        raise FileFormatError(
            f"{path}: episode {ep} has {len(frames)} frames of {key}, its data {steps} rows"
        )
    return frames[:steps]


def _names(feature: Any) -> list[str] | None:
    """A feature's value names from info.json: v3.0's list, or v2.x's {"motors": [...]}."""
    names = (feature or {}).get("names") if isinstance(feature, dict) else None
    if isinstance(names, dict) and len(names) == 1:
        names = next(iter(names.values()))
    if isinstance(names, list) and all(isinstance(n, str) for n in names):
        return names
    return None


def _feature_names(
    key: str, width: int, robot: str | None, source: dict[str, list[str]] | None = None
) -> list[str] | None:
    """info.json's `names` of a written feature: those the LeRobot source gave it (when they fit),
    else the motor names of `robot` (state, action, velocity, effort), the BME's entries, or None."""
    ours = {v: k for k, v in OPTIONAL.items()} | {STATE: "qpos", ACTION: "action"}
    given = (source or {}).get(ours.get(key, ""))
    if given is not None and len(given) == width:
        return list(given)
    if key in (STATE, ACTION, OPTIONAL["qvel"], OPTIONAL["effort"]):
        return motor_names(robot, width)
    if key == OPTIONAL["bme"]:
        return [f"bme_{i}{j}" for i in range(3) for j in range(3)]
    return None


def write_lerobot_v3(
    episodes: list[RecordedEpisode],
    root: str | Path,
    task: str | None = None,
    robot_type: str | None = None,
    codec: str | None = None,
) -> Path:
    """Write `episodes` as one LeRobot v3.0 dataset laid out as lerobot 0.4 writes it: all rows in one
    data file, each camera in one video file, episode metadata (with the per-episode `stats/...`
    columns) in one parquet file, `meta/stats.json` with quantiles and camera statistics (see
    `manidp.data.lerobot_stats`), an integer fps and the motor names of `robot_type`.

    Numbers are stored as float32, as LeRobot stores them; the float64 values are kept beside them in
    `meta/manidp_float64.parquet`, which LeRobot ignores and `read_lerobot` uses for every episode
    whose float32 columns still match it, so a round trip through manidp is bit-exact. A qvel that
    the reader derived from qpos (`attrs["qvel_derived"]`) is not written. The folder appears whole
    or not at all (written beside it, then renamed)."""
    import pyarrow as pa

    if not episodes:
        raise InvalidInputError("no episodes to write")
    root = Path(root)
    if root.exists():
        raise InvalidInputError(f"{root} exists; choose a new folder for the dataset")
    first = episodes[0]
    fps = first.fps
    if not float(fps).is_integer():
        raise InvalidInputError(
            f"{first.source}: recorded at {fps:g} Hz, but LeRobot v3.0 stores an integer fps; bring it to "
            "an integer rate first (convert --fps)"
        )
    cams = sorted(first.images)
    dims = {"qpos": first.qpos.shape[1], "action": first.action.shape[1]}
    optional = {n: getattr(first, n) for n in OPTIONAL if getattr(first, n) is not None}
    optional = {n: v for n, v in optional.items() if v.size or n != "object_state"}
    if any(e.attrs.get("qvel_derived") for e in episodes):
        optional.pop("qvel", None)  # derived from qpos by the reader: not data the recorder had
    for e in episodes:
        if e.fps != fps or sorted(e.images) != cams:
            raise InvalidInputError(
                f"{e.source}: its rate ({e.fps:g} Hz) or cameras ({cams and sorted(e.images)}) differ from "
                f"{first.source}'s ({fps:g} Hz, {cams}); one dataset holds one rate and one set of cameras"
            )
        widths = {**dims, **{n: v.shape[1:] for n, v in optional.items()}}
        for name, want in widths.items():
            value = getattr(e, name)
            have = None if value is None else (value.shape[1] if name in dims else value.shape[1:])
            if have != want:
                raise InvalidInputError(
                    f"{e.source}: {name} has {_describe(have)} per step, {first.source} has "
                    f"{_describe(want)}; every episode of a dataset must have the same widths"
                )
    fps = int(fps)
    task_names = [task or str(e.attrs.get("task", "")) for e in episodes]
    tasks = sorted(set(task_names))
    task_of = {t: i for i, t in enumerate(tasks)}
    numeric = [STATE, ACTION, *(OPTIONAL[n] for n in OPTIONAL if n in optional)]
    video_keys = [IMAGE_PREFIX + c for c in cams]
    source_names = (
        first.attrs.get("lerobot_names") if isinstance(first.attrs.get("lerobot_names"), dict) else None
    )
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}.", suffix=".tmp", dir=root.parent))
    try:
        exact: dict[str, list[np.ndarray]] = {k: [] for k in numeric}
        columns: dict[str, list[np.ndarray]] = {k: [] for k in [*numeric, *DEFAULT_FEATURES]}
        meta_rows, offset = [], 0
        for ep, e in enumerate(episodes):
            n = len(e)
            values: dict[str, np.ndarray] = {STATE: e.qpos, ACTION: e.action}
            for name in optional:
                values[OPTIONAL[name]] = getattr(e, name).reshape(n, -1)
            for k in numeric:
                exact[k].append(values[k])
                values[k] = values[k].astype(np.float32)
            values.update(
                timestamp=(np.arange(n) / fps).astype(np.float32),
                frame_index=np.arange(n, dtype=np.int64),
                episode_index=np.full(n, ep, dtype=np.int64),
                index=np.arange(offset, offset + n, dtype=np.int64),
                task_index=np.full(n, task_of[task_names[ep]], dtype=np.int64),
            )
            for k in columns:
                columns[k].append(values[k])
            row: dict[str, Any] = {
                "episode_index": ep,
                "tasks": [task_names[ep]],
                "length": n,
                "data/chunk_index": 0,
                "data/file_index": 0,
                "dataset_from_index": offset,
                "dataset_to_index": offset + n,
            }
            for key in video_keys:
                row[f"videos/{key}/chunk_index"] = 0
                row[f"videos/{key}/file_index"] = 0
                row[f"videos/{key}/from_timestamp"] = offset / fps
                row[f"videos/{key}/to_timestamp"] = (offset + n) / fps
            stats = {k: numeric_stats(values[k]) for k in numeric}
            stats.update({IMAGE_PREFIX + c: image_stats(e.images[c]) for c in cams})
            stats.update({k: numeric_stats(values[k]) for k in DEFAULT_FEATURES})
            for key in [*numeric, *video_keys, *DEFAULT_FEATURES]:
                for stat, value in as_lists(stats[key]).items():
                    row[f"stats/{key}/{stat}"] = value
            row["meta/episodes/chunk_index"] = 0
            row["meta/episodes/file_index"] = 0
            meta_rows.append((row, stats))
            offset += n
        data = {k: _arrow_column(np.concatenate(parts)) for k, parts in columns.items()}
        _write_parquet(pa.table(data), tmp / V3_DATA.format(chunk_index=0, file_index=0))
        side = {"index": pa.array(np.arange(offset, dtype=np.int64))}
        side.update({k: _arrow_column(np.concatenate(parts)) for k, parts in exact.items()})
        _write_parquet(pa.table(side), tmp / FLOAT64_COPY)
        episodes_table = pa.Table.from_pylist([row for row, _ in meta_rows])
        _write_parquet(episodes_table, tmp / V3_EPISODES.format(chunk_index=0, file_index=0))
        _write_parquet(_tasks_table(tasks), tmp / "meta" / "tasks.parquet")
        features: dict[str, Any] = {}
        for k in numeric:
            width = columns[k][0].shape[1]
            features[k] = {
                "dtype": "float32",
                "shape": [width],
                "names": _feature_names(k, width, robot_type, source_names),
            }
        for cam, key in zip(cams, video_keys, strict=True):
            frames = np.concatenate([e.images[cam] for e in episodes])
            path = encode_video(
                tmp / V3_VIDEO.format(video_key=key, chunk_index=0, file_index=0), frames, fps, codec
            )
            h, w = frames.shape[1:3]
            features[key] = {
                "dtype": "video",
                "shape": [h, w, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": _codec_of(path),
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": False,
                    "video.fps": fps,
                    "video.channels": 3,
                    "has_audio": False,
                },
            }
        for k in DEFAULT_FEATURES:
            features[k] = {"dtype": str(columns[k][0].dtype), "shape": [1], "names": None}
        info = {
            "codebase_version": "v3.0",
            "robot_type": robot_type,
            "total_episodes": len(episodes),
            "total_frames": offset,
            "total_tasks": len(tasks),
            "chunks_size": 1000,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": fps,
            "splits": {"train": f"0:{len(episodes)}"},
            "data_path": V3_DATA,
            "video_path": V3_VIDEO if cams else None,
            "features": features,
        }
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n")
        totals = {k: as_lists(merge_stats([s[k] for _, s in meta_rows])) for k in features}
        (tmp / "meta" / "stats.json").write_text(json.dumps(totals, indent=4) + "\n")
        os.replace(tmp, root)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return root


def _arrow_column(v: np.ndarray):
    """(N,) values as a plain column, (N, n) as fixed-size lists of n (LeRobot's Sequence)."""
    import pyarrow as pa

    if v.ndim == 2:
        return pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1)), v.shape[1])
    return pa.array(v)


def _tasks_table(tasks: list[str]):
    """meta/tasks.parquet: task_index with the task text as the (pandas) index, as LeRobot keeps it."""
    import pyarrow as pa

    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks)})
    column = lambda name, kind, numpy: {  # noqa: E731
        "name": name, "field_name": name, "pandas_type": kind, "numpy_type": numpy, "metadata": None,
    }  # fmt: skip
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [column("task_index", "int64", "int64"), column("task", "unicode", "object")],
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def _describe(width: Any) -> str:
    """'14 values', 'shape (3, 3)' or 'none' for the width messages of `write_lerobot_v3`."""
    if width is None:
        return "none"
    if isinstance(width, int):
        return f"{width} values"
    return f"{width[0]} values" if len(width) == 1 else f"shape {tuple(width)}"


def _write_parquet(table, path: Path) -> None:
    import pyarrow.parquet as pq

    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _codec_of(path: Path) -> str:
    """The codec's canonical name ("h264", "av1", ...), as LeRobot records it."""
    import av

    with av.open(str(path)) as c:
        return c.streams.video[0].codec.canonical_name
