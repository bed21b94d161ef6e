"""Readers of robot data: ALOHA / X-Trainer HDF5 (raw and JPEG images), LeRobot v2.1 and v3.0, and
the lossless round trip native -> LeRobot v3.0 -> native."""

import io
import json

import h5py
import numpy as np
import pytest
from PIL import Image

from manidp.data.aloha_hdf5 import read_aloha_hdf5
from manidp.data.formats import detect_format, load_recorded, load_training_episodes
from manidp.data.lerobot import read_lerobot, write_lerobot_v3
from manidp.data.recorded import RecordedEpisode
from manidp.data.video_io import encode_video
from manidp.errors import FileFormatError, InvalidInputError, ShapeError


def smooth_frames(steps: int, h: int = 32, w: int = 48, seed: int = 0) -> np.ndarray:
    """Frames a video codec keeps nearly intact: colour ramps that move with t."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    a, b, c = rng.integers(1, 5, size=3)
    return np.stack(
        [
            np.stack([(a * x + 3 * t) % 256, (b * y + 2 * t) % 256, (c * (x + y) + t) % 256], -1)
            for t in range(steps)
        ]
    ).astype(np.uint8)


def trajectory(steps: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    qpos = np.cumsum(rng.normal(0, 0.01, (steps, 14)), axis=0)
    return qpos, qpos + rng.normal(0, 0.005, (steps, 14))


def write_aloha_file(path, steps=20, compress=False, xtrainer=False, cameras=("cam_high", "cam_left_wrist")):
    """An episode as ALOHA's recorder writes it: 50 Hz, no fps attribute, images raw or as padded
    JPEG bytes encoded by OpenCV (which reads the array as BGR)."""
    qpos, action = trajectory(steps)
    frames = {c: smooth_frames(steps, seed=i) for i, c in enumerate(cameras)}
    with h5py.File(path, "w") as f:
        f.attrs["sim"] = False
        f.attrs["compress"] = compress
        f["/observations/qpos"] = qpos
        f["/observations/qvel"] = qpos if xtrainer else np.gradient(qpos, 0.02, axis=0)
        f["/observations/effort"] = np.zeros((steps, 14))
        f["/action"] = action
        f["/base_action"] = np.zeros((steps, 2))
        lengths = []
        for c, fr in frames.items():
            if not compress:
                f[f"/observations/images/{c}"] = fr
                continue
            bufs = []
            for img in fr:
                out = io.BytesIO()
                Image.fromarray(img[..., ::-1]).save(out, format="JPEG", quality=95)  # BGR, as cv2 sees it
                bufs.append(np.frombuffer(out.getvalue(), np.uint8))
            width = max(len(b) for b in bufs) + 100
            padded = np.zeros((steps, width), np.uint8)
            for t, b in enumerate(bufs):
                padded[t, : len(b)] = b
            f[f"/observations/images/{c}"] = padded
            lengths.append([len(b) for b in bufs])
        if compress:
            f["/compress_len"] = np.array(lengths)
    return qpos, action, frames


def test_aloha_raw_images_and_downsampling(tmp_path):
    qpos, action, frames = write_aloha_file(tmp_path / "episode_0.hdf5", steps=23)
    ep = read_aloha_hdf5(tmp_path / "episode_0.hdf5", cameras=("top",), camera_map={"cam_high": "top"})
    assert ep.fps == 50 and len(ep) == 23 and ep.base_action.shape == (23, 2)
    np.testing.assert_array_equal(ep.qpos, qpos)
    np.testing.assert_array_equal(ep.images["top"], frames["cam_high"])
    low = ep.downsample(10.0)
    assert low.fps == 10 and len(low) == 5  # steps 0, 5, 10, 15, 20
    np.testing.assert_array_equal(low.qpos, qpos[::5])
    np.testing.assert_array_equal(low.action, action[[4, 9, 14, 19, 22]])  # the last command of each block
    np.testing.assert_array_equal(ep.downsample(10.0, action_at="block_start").action, action[::5])
    np.testing.assert_array_equal(low.images["top"], frames["cam_high"][::5])
    with pytest.raises(InvalidInputError, match="ratio must be an integer"):
        ep.downsample(15.0)


def test_aloha_jpeg_images_decode_like_opencv(tmp_path):
    _, _, frames = write_aloha_file(tmp_path / "e.hdf5", steps=6, compress=True)
    ep = read_aloha_hdf5(tmp_path / "e.hdf5", cameras=None)
    assert sorted(ep.images) == ["cam_high", "cam_left_wrist"]
    for cam, fr in frames.items():
        assert ep.images[cam].shape == fr.shape
        assert np.abs(ep.images[cam].astype(int) - fr).mean() < 3.0  # JPEG at quality 95, channels in order


def test_xtrainer_qvel_copy_is_recomputed(tmp_path):
    qpos, _, _ = write_aloha_file(tmp_path / "e.hdf5", steps=10, xtrainer=True, cameras=())
    ep = read_aloha_hdf5(tmp_path / "e.hdf5")
    np.testing.assert_allclose(ep.qvel, np.gradient(qpos, 0.02, axis=0))


def test_training_episodes_compute_bmes_on_the_robot(tmp_path):
    write_aloha_file(tmp_path / "a.hdf5", steps=10, cameras=())
    (tmp_path / ".a.tmp.hdf5").write_bytes(b"partial")  # a writer's temporary: never an episode
    eps = load_training_episodes(tmp_path, robot="aloha", kind="brm")
    assert len(eps) == 1 and eps[0].bme.shape == (2, 3, 3) and np.isfinite(eps[0].bme).all()
    with pytest.raises(FileFormatError, match="name the robot"):
        load_training_episodes(tmp_path)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("/action", None, r"lacks the dataset\(s\) \['/action'\]"),
        ("/observations/images/cam_high", np.zeros((3, 4, 4, 3), np.uint8), "has 3 frames"),
        ("/observations/effort", np.zeros((20, 3, 2)), "effort must be"),
        ("/observations/qpos", np.full((20, 14), np.nan), "qpos holds NaN"),
    ],
)
def test_malformed_aloha_files_name_file_and_key(tmp_path, key, value, message):
    path = tmp_path / "bad.hdf5"
    write_aloha_file(path, cameras=("cam_high",))
    with h5py.File(path, "a") as f:
        del f[key]
        if value is not None:
            f[key] = value
    with pytest.raises((FileFormatError, ShapeError, InvalidInputError), match=message) as err:
        read_aloha_hdf5(path, cameras=None)
    assert "bad.hdf5" in str(err.value)


def test_truncated_hdf5_and_bad_jpeg(tmp_path):
    path = tmp_path / "t.hdf5"
    write_aloha_file(path, cameras=())
    path.write_bytes(path.read_bytes()[:300])
    with pytest.raises(FileFormatError, match=r"t\.hdf5"):
        read_aloha_hdf5(path)
    path = tmp_path / "j.hdf5"
    write_aloha_file(path, steps=4, compress=True, cameras=("cam_high",))
    with h5py.File(path, "a") as f:
        f["/observations/images/cam_high"][2] = 7
    with pytest.raises(FileFormatError, match="frame 2 is not a decodable JPEG"):
        read_aloha_hdf5(path, cameras=None)
    with pytest.raises(FileFormatError, match="no camera"):
        read_aloha_hdf5(tmp_path / "j.hdf5", cameras=("front",))


def native_episodes(n=3, steps=(12, 9, 15), cameras=("top",)):
    out = []
    for i in range(n):
        qpos, action = trajectory(steps[i], seed=i)
        out.append(
            RecordedEpisode(
                qpos=qpos,
                action=action,
                fps=10.0,
                source=f"ep{i}",
                qvel=np.gradient(qpos, 0.1, axis=0),
                object_state=np.random.default_rng(i).normal(size=(steps[i], 7)),
                bme=np.tile(np.eye(3), (steps[i], 1, 1)) * (1 + i),
                images={c: smooth_frames(steps[i], seed=10 * i + k) for k, c in enumerate(cameras)},
                attrs={"task": "box_lifting"},
            )
        )
    return out


def test_native_to_lerobot_v3_and_back_is_lossless(tmp_path):
    eps = native_episodes()
    root = write_lerobot_v3(eps, tmp_path / "ds", robot_type="aloha")
    assert detect_format(root) == "lerobot"
    assert [p.name for p in (root / "data").rglob("*.parquet")] == [
        "file-000.parquet"
    ]  # episodes share a file
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_frames"] == 36
    back = read_lerobot(root, cameras=None)
    assert [len(b) for b in back] == [12, 9, 15]
    for a, b in zip(eps, back, strict=True):
        np.testing.assert_array_equal(b.qpos, a.qpos)  # float64 columns: bit-exact
        np.testing.assert_array_equal(b.action, a.action)
        np.testing.assert_array_equal(b.qvel, a.qvel)
        np.testing.assert_array_equal(b.object_state, a.object_state)
        np.testing.assert_array_equal(b.bme, a.bme)
        assert np.abs(b.images["top"].astype(int) - a.images["top"]).mean() < 4.0  # video is lossy
        assert b.attrs["task"] == "box_lifting"
    only = read_lerobot(root, episodes=[1])
    np.testing.assert_array_equal(only[0].qpos, eps[1].qpos)
    with pytest.raises(InvalidInputError, match="exists"):
        write_lerobot_v3(eps, root)


def test_lerobot_v21_reader(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = tmp_path / "v21"
    eps = native_episodes(2, steps=(8, 11))
    features = {
        "observation.state": {"dtype": "float32", "shape": [14]},
        "action": {"dtype": "float32", "shape": [14]},
        "observation.images.cam_high": {"dtype": "video", "shape": [32, 48, 3]},
    }
    info = {
        "codebase_version": "v2.1",
        "fps": 10,
        "chunks_size": 1000,
        "features": features,
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
    }
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps(info))
    lines = []
    for i, e in enumerate(eps):
        n = len(e)
        table = pa.table(
            {
                "observation.state": pa.array(e.qpos.astype(np.float32).tolist(), pa.list_(pa.float32())),
                "action": pa.array(e.action.astype(np.float32).tolist(), pa.list_(pa.float32())),
                "frame_index": pa.array(np.arange(n)),
                "episode_index": pa.array(np.full(n, i)),
                "task_index": pa.array(np.zeros(n, np.int64)),
            }
        )
        table = table.take(pa.array(np.arange(n)[::-1].copy()))  # rows out of order: sorted on read
        path = root / f"data/chunk-000/episode_{i:06d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, path)
        encode_video(
            root / f"videos/chunk-000/observation.images.cam_high/episode_{i:06d}.mp4", e.images["top"], 10
        )
        lines.append(json.dumps({"episode_index": i, "tasks": ["pour"], "length": n}))
    (root / "meta" / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    (root / "meta" / "tasks.jsonl").write_text(json.dumps({"task_index": 0, "task": "pour"}) + "\n")
    back = load_recorded(root, cameras=("top",), camera_map={"cam_high": "top"})
    for a, b in zip(eps, back, strict=True):
        np.testing.assert_allclose(b.qpos, a.qpos, atol=1e-6)  # float32 in the file
        assert b.images["top"].shape == a.images["top"].shape and b.attrs["task"] == "pour"


def test_malformed_lerobot_datasets(tmp_path):
    root = write_lerobot_v3(native_episodes(2, steps=(6, 5)), tmp_path / "ds")
    video = next((root / "videos").rglob("*.mp4"))
    video.write_bytes(video.read_bytes()[:200])
    with pytest.raises(FileFormatError, match=r"file-000\.mp4"):
        read_lerobot(root, cameras=("top",))
    np.testing.assert_array_equal(
        read_lerobot(root)[0].qpos.shape, (6, 14)
    )  # state without cameras still reads
    info = json.loads((root / "meta" / "info.json").read_text())
    del info["features"]["action"]
    (root / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(FileFormatError, match="feature 'action' missing"):
        read_lerobot(root)
    (root / "meta" / "info.json").write_text("{")
    with pytest.raises(FileFormatError, match=r"info\.json"):
        read_lerobot(root)
    with pytest.raises(FileFormatError, match="neither"):
        detect_format(tmp_path)
