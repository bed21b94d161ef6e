"""The LeRobot v3.0 writer (issue 22): the files it writes have the layout lerobot itself writes,
field by field, with per-episode and dataset statistics LeRobot's tools can merge; float32 columns
for LeRobot and a float64 copy that keeps manidp's own round trip bit-exact."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from manidp.data.lerobot import FLOAT64_COPY, motor_names, read_lerobot, write_lerobot_v3
from manidp.data.lerobot_stats import image_stats, merge_stats, numeric_stats, sample_frame_indices
from manidp.data.recorded import RecordedEpisode
from manidp.errors import InvalidInputError
from tests.data.test_readers import native_episodes

# The v3.0 layout as lerobot 0.4.4 (huggingface/lerobot tag v0.4.4, the release that writes
# codebase_version v3.0) writes it, read from its sources and written down here as data:
#   src/lerobot/datasets/utils.py          DEFAULT_FEATURES, create_empty_dataset_info (info.json keys),
#                                          get_hf_features_from_features (data column types),
#                                          flatten_dict ("stats/<feature>/<stat>" column names)
#   src/lerobot/datasets/lerobot_dataset.py save_episode, _save_episode_data, _save_episode_video,
#                                          _save_episode_metadata (meta/episodes columns and order)
#   src/lerobot/datasets/compute_stats.py  DEFAULT_QUANTILES, compute_episode_stats (stats per feature;
#                                          camera stats per channel in [0, 1], shape (3, 1, 1))
#   src/lerobot/datasets/video_utils.py    get_video_info (the video "info" keys, integer video.fps)
INFO_KEYS = [
    "codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks", "chunks_size",
    "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits", "data_path", "video_path",
    "features",
]  # fmt: skip
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
DEFAULT_FEATURES = {  # appended after the user's features, in this order
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
CAMERA_NAMES = ["height", "width", "channels"]
VIDEO_INFO_KEYS = [
    "video.height", "video.width", "video.codec", "video.pix_fmt", "video.is_depth_map", "video.fps",
    "video.channels", "has_audio",
]  # fmt: skip
STATS = ["min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"]
EPISODE_HEAD = [
    ("episode_index", "int64"), ("tasks", "list<string>"), ("length", "int64"),
    ("data/chunk_index", "int64"), ("data/file_index", "int64"),
    ("dataset_from_index", "int64"), ("dataset_to_index", "int64"),
]  # fmt: skip
EPISODE_VIDEO = [("chunk_index", "int64"), ("file_index", "int64"), ("from_timestamp", "double"),
                 ("to_timestamp", "double")]  # fmt: skip
EPISODE_TAIL = [("meta/episodes/chunk_index", "int64"), ("meta/episodes/file_index", "int64")]
STAT_TYPES = {  # the arrow type of each stats/<feature>/<stat> column, by the feature's dtype
    "float32": dict.fromkeys(STATS, "list<double>") | {"count": "list<int64>"},
    "int64": dict.fromkeys(STATS, "list<double>")
    | {"min": "list<int64>", "max": "list<int64>", "count": "list<int64>"},
    "video": dict.fromkeys(STATS, "list<list<list<double>>>") | {"count": "list<int64>"},
}
DATA_TYPES = {"float32": "float", "int64": "int64"}  # scalar columns; (n,) ones are fixed lists of n


def kind(t: pa.DataType) -> str:
    """An arrow type in a short, name-free spelling: list<double>, fixed<float>[14], int64."""
    if pa.types.is_fixed_size_list(t):
        return f"fixed<{kind(t.value_type)}>[{t.list_size}]"
    if pa.types.is_list(t) or pa.types.is_large_list(t):
        return f"list<{kind(t.value_type)}>"
    return str(t)


def expected_episode_columns(features: dict) -> list[tuple[str, str]]:
    columns = list(EPISODE_HEAD)
    for key, ft in features.items():
        if ft["dtype"] == "video":
            columns += [(f"videos/{key}/{name}", t) for name, t in EPISODE_VIDEO]
    for key, ft in features.items():
        columns += [(f"stats/{key}/{s}", STAT_TYPES[ft["dtype"]][s]) for s in STATS]
    return columns + EPISODE_TAIL


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    eps = native_episodes()  # 3 episodes (12, 9, 15 steps), qvel, object state, BME, camera "top"
    root = write_lerobot_v3(eps, tmp_path_factory.mktemp("lr") / "ds", robot_type="aloha")
    return eps, root


def test_written_layout_matches_lerobot_v3_field_by_field(written):
    _, root = written
    info = json.loads((root / "meta" / "info.json").read_text())
    assert list(info) == INFO_KEYS
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "aloha"
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (3, 36, 1)
    assert (info["chunks_size"], info["data_files_size_in_mb"], info["video_files_size_in_mb"]) == (
        1000,
        100,
        200,
    )
    assert info["fps"] == 10 and isinstance(info["fps"], int)
    assert info["splits"] == {"train": "0:3"}
    assert (info["data_path"], info["video_path"]) == (DATA_PATH, VIDEO_PATH)
    features = info["features"]
    user = {
        "observation.state": 14, "action": 14, "observation.velocity": 14, "observation.object_state": 7,
        "observation.bme": 9,
    }  # fmt: skip
    assert list(features) == [*user, "observation.images.top", *DEFAULT_FEATURES]
    for key, width in user.items():
        assert features[key]["dtype"] == "float32" and features[key]["shape"] == [width], key
        assert set(features[key]) == {"dtype", "shape", "names"}
    for key, ft in DEFAULT_FEATURES.items():
        assert features[key] == ft, key
    cam = features["observation.images.top"]
    assert cam["dtype"] == "video" and cam["shape"] == [32, 48, 3] and cam["names"] == CAMERA_NAMES
    assert list(cam["info"]) == VIDEO_INFO_KEYS
    assert cam["info"]["video.fps"] == 10 and isinstance(cam["info"]["video.fps"], int)
    size = (cam["info"]["video.height"], cam["info"]["video.width"], cam["info"]["video.channels"])
    assert size == (32, 48, 3)
    assert cam["info"]["video.codec"] in ("h264", "av1", "mpeg4")  # the codec's canonical name
    assert cam["info"]["video.pix_fmt"] == "yuv420p" and cam["info"]["has_audio"] is False

    data = pq.read_schema(root / DATA_PATH.format(chunk_index=0, file_index=0))
    want = [
        (k, DATA_TYPES[ft["dtype"]] if ft["shape"] == [1] else f"fixed<float>[{ft['shape'][0]}]")
        for k, ft in features.items()
        if ft["dtype"] != "video"
    ]
    assert [(f.name, kind(f.type)) for f in data] == want

    meta = pq.read_schema(root / "meta/episodes/chunk-000/file-000.parquet")
    assert [(f.name, kind(f.type)) for f in meta] == expected_episode_columns(features)

    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert list(stats) == list(features)
    for key, ft in features.items():
        assert list(stats[key]) == STATS, key
        shape = (3, 1, 1) if ft["dtype"] == "video" else tuple(ft["shape"])
        for s in STATS:
            assert np.asarray(stats[key][s]).shape == ((1,) if s == "count" else shape), (key, s)

    tasks = pq.read_table(root / "meta" / "tasks.parquet")  # a pandas frame: task_index, indexed by task
    assert tasks.to_pydict() == {"task_index": [0], "task": ["box_lifting"]}
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]


def test_per_episode_stats_are_those_of_the_stored_rows(written):
    eps, root = written
    rows = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    for e, row in zip(eps, rows, strict=True):
        q = e.qpos.astype(np.float32).astype(np.float64)
        got = {s: np.asarray(row[f"stats/observation.state/{s}"]) for s in STATS}
        np.testing.assert_array_equal(got["min"], q.min(0))
        np.testing.assert_array_equal(got["max"], q.max(0))
        np.testing.assert_allclose(got["mean"], q.mean(0), rtol=1e-12)
        np.testing.assert_allclose(got["std"], q.std(0), rtol=1e-12)
        assert got["count"].tolist() == [len(e)]
        for s, p in (("q01", 0.01), ("q10", 0.1), ("q50", 0.5), ("q90", 0.9), ("q99", 0.99)):
            np.testing.assert_allclose(got[s], np.quantile(q, p, axis=0), rtol=1e-12)
        assert row["stats/frame_index/max"] == [len(e) - 1]
        assert row["stats/episode_index/min"] == [row["episode_index"]]
        img = {s: np.asarray(row[f"stats/observation.images.top/{s}"]) for s in STATS}
        frames = e.images["top"].astype(np.float64) / 255
        np.testing.assert_allclose(img["mean"][:, 0, 0], frames.reshape(-1, 3).mean(0), rtol=1e-9)
        np.testing.assert_allclose(img["max"][:, 0, 0], frames.reshape(-1, 3).max(0))
        assert img["count"].tolist() == [len(e)]  # fewer than 100 frames: every frame is sampled
        assert (
            (0 <= img["min"]) & (img["q01"] <= img["q50"]) & (img["q50"] <= img["q99"]) & (img["max"] <= 1)
        ).all()


def test_stats_json_merges_the_episodes_as_lerobot_does(written):
    eps, root = written
    stats = json.loads((root / "meta" / "stats.json").read_text())
    q = np.concatenate([e.qpos for e in eps]).astype(np.float32).astype(np.float64)
    s = stats["observation.state"]
    np.testing.assert_array_equal(s["min"], q.min(0))
    np.testing.assert_array_equal(s["max"], q.max(0))
    np.testing.assert_allclose(s["mean"], q.mean(0), rtol=1e-10)
    np.testing.assert_allclose(s["std"], q.std(0), rtol=1e-8)  # pooled within + between episodes
    assert s["count"] == [36] and stats["index"]["max"] == [35] and stats["index"]["min"] == [0]
    per = [numeric_stats(e.qpos.astype(np.float32)) for e in eps]
    weights = np.array([len(e) for e in eps])[:, None] / 36
    np.testing.assert_allclose(
        s["q50"], (weights * np.stack([p["q50"] for p in per])).sum(0)
    )  # count-weighted
    img = np.asarray(stats["observation.images.top"]["mean"])
    frames = np.concatenate([e.images["top"] for e in eps]).astype(np.float64) / 255
    assert img.shape == (3, 1, 1)
    np.testing.assert_allclose(img[:, 0, 0], frames.reshape(-1, 3).mean(0), rtol=1e-9)


def test_camera_stats_sample_and_downscale_long_episodes():
    assert sample_frame_indices(40).tolist() == list(range(40))
    picked = sample_frame_indices(1000)
    assert len(picked) == 177 and picked[0] == 0 and picked[-1] == 999  # int(1000 ** 0.75)
    assert len(sample_frame_indices(10**6)) == 10_000
    frames = np.zeros((2, 480, 640, 3), np.uint8)
    frames[:, ::4, ::4, 0] = 255  # only the pixels a stride of int(640 / 150) = 4 keeps are red
    stats = image_stats(frames)
    assert stats["mean"].shape == (3, 1, 1) and stats["count"].tolist() == [2]
    np.testing.assert_allclose(stats["mean"][:, 0, 0], [1.0, 0.0, 0.0])
    small = np.zeros((3, 16, 24, 3), np.uint8)
    small[:, ::4, ::4, 0] = 255  # below 300 pixels nothing is strided
    np.testing.assert_allclose(image_stats(small)["mean"][0, 0, 0], 1 / 16)


def test_camera_stats_from_pixel_counts_equal_those_of_the_pixels():
    frames = np.random.default_rng(5).integers(0, 256, (7, 20, 30, 3)).astype(np.uint8)
    frames[..., 2] //= 7  # a skewed channel
    fast = image_stats(frames)
    pixels = frames.reshape(-1, 3).astype(np.float64) / 255
    slow = numeric_stats(pixels)
    for key in ("min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99"):
        np.testing.assert_allclose(fast[key][:, 0, 0], slow[key], rtol=1e-12, atol=1e-15, err_msg=key)


def test_one_row_episode_stats_and_merging():
    one = numeric_stats(np.array([[1.0, 2.0]]))
    assert one["std"].tolist() == [0.0, 0.0] and one["q10"].tolist() == [1.0, 2.0]  # quantiles: the mean
    a, b = numeric_stats(np.array([0.0, 2.0])), numeric_stats(np.array([4.0, 6.0, 8.0, 10.0]))
    m = merge_stats([a, b])
    assert m["count"].tolist() == [6] and m["min"].tolist() == [0.0] and m["max"].tolist() == [10.0]
    np.testing.assert_allclose(m["mean"], [5.0])
    np.testing.assert_allclose(m["std"], [np.std([0, 2, 4, 6, 8, 10])])


def test_float32_for_lerobot_and_a_bit_exact_copy_for_manidp(written, tmp_path):
    eps, root = written
    data = pq.read_table(root / DATA_PATH.format(chunk_index=0, file_index=0))
    stored = np.stack(data.column("observation.state").to_pylist())
    np.testing.assert_array_equal(stored, np.concatenate([e.qpos for e in eps]).astype(np.float32))
    back = read_lerobot(root)
    for a, b in zip(eps, back, strict=True):
        for name in ("qpos", "action", "qvel", "object_state", "bme"):
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name))  # float64, bit-exact
    # A LeRobot tool that rewrites episode 1's rows leaves the copy stale there: that episode is read
    # from the dataset's own float32 columns, the others still from the copy.
    import shutil

    edited = tmp_path / "edited"
    shutil.copytree(root, edited)
    path = edited / DATA_PATH.format(chunk_index=0, file_index=0)
    rows = np.stack(data.column("observation.state").to_pylist())
    rows[12:21] += np.float32(0.5)
    col = pa.FixedSizeListArray.from_arrays(pa.array(rows.reshape(-1)), 14)
    pq.write_table(data.set_column(0, "observation.state", col), path)
    a, b, c = read_lerobot(edited)
    np.testing.assert_array_equal(a.qpos, eps[0].qpos)
    np.testing.assert_array_equal(b.qpos, rows[12:21].astype(np.float64))
    np.testing.assert_array_equal(b.action, eps[1].action)  # its action still matches the copy
    np.testing.assert_array_equal(c.qpos, eps[2].qpos)
    (edited / FLOAT64_COPY).unlink()  # without the copy: LeRobot's float32 values
    np.testing.assert_array_equal(read_lerobot(edited)[0].qpos, eps[0].qpos.astype(np.float32))


def test_older_manidp_datasets_with_float64_columns_still_read(written, tmp_path):
    import shutil

    eps, root = written
    old = tmp_path / "old"
    shutil.copytree(root, old)
    (old / FLOAT64_COPY).unlink()
    path = old / DATA_PATH.format(chunk_index=0, file_index=0)
    table = pq.read_table(path)
    q = np.concatenate([e.qpos for e in eps])
    col = pa.FixedSizeListArray.from_arrays(pa.array(q.reshape(-1)), 14)  # float64, as manidp wrote before
    pq.write_table(table.set_column(0, "observation.state", col), path)
    info = json.loads((old / "meta" / "info.json").read_text())
    info["features"]["observation.state"].update(dtype="float64", names=None)
    info["fps"] = 10.0
    (old / "meta" / "info.json").write_text(json.dumps(info))
    for a, b in zip(eps, read_lerobot(old), strict=True):
        np.testing.assert_array_equal(b.qpos, a.qpos)


def test_motor_names_and_robot_type():
    assert motor_names("aloha", 14)[:7] == [
        "left_waist", "left_shoulder", "left_elbow", "left_forearm_roll", "left_wrist_angle",
        "left_wrist_rotate", "left_gripper",
    ]  # fmt: skip
    assert motor_names("aloha", 14)[7] == "right_waist" and motor_names("aloha", 14)[-1] == "right_gripper"
    assert motor_names("nova2_xtrainer", 14)[:2] == ["left_joint1", "left_joint2"]
    assert motor_names(None, 14)[0] == "left_joint_1" and motor_names("so100", 14)[6] == "left_gripper"
    assert motor_names("aloha", 5) == [f"value_{i}" for i in range(5)]  # not the dual-arm layout


def test_a_derived_qvel_is_not_written(tmp_path):
    q = np.cumsum(np.random.default_rng(0).normal(0, 0.01, (6, 14)), axis=0)
    e = RecordedEpisode(qpos=q, action=q, fps=50.0, source="e", qvel=q * 0, attrs={"qvel_derived": True})
    root = write_lerobot_v3([e], tmp_path / "ds")
    features = json.loads((root / "meta" / "info.json").read_text())["features"]
    assert "observation.velocity" not in features and "observation.object_state" not in features
    assert read_lerobot(root)[0].qvel is None


def test_a_rate_lerobot_cannot_store_is_refused(tmp_path):
    q = np.zeros((4, 14))
    with pytest.raises(
        InvalidInputError, match=r"e: recorded at 12.5 Hz, but LeRobot v3.0 stores an integer fps"
    ):
        write_lerobot_v3([RecordedEpisode(qpos=q, action=q, fps=12.5, source="e")], tmp_path / "ds")
    assert not (tmp_path / "ds").exists()
