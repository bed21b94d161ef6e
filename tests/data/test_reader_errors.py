"""Issue 21: malformed robot data is refused where it is read, with one message naming the file (or
key) and what was expected: ragged LeRobot rows, widths that do not fit the robot, malformed
info.json, path templates, cell types and HDF5 attributes."""

import json

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from manidp.data.dataset import load_episode
from manidp.data.episodes import read_qpos, write_episode
from manidp.data.formats import hdf5_at_policy_rate, load_recorded, load_training_episodes
from manidp.data.lerobot import read_lerobot, write_lerobot_v3
from manidp.data.recorded import RecordedEpisode
from manidp.errors import FileFormatError, InvalidInputError

from .test_readers import native_episodes, trajectory


def lerobot(tmp_path, n=2, steps=(6, 5)):
    return write_lerobot_v3(native_episodes(n, steps=steps, cameras=()), tmp_path / "ds")


def data_file(root):
    return root / "data/chunk-000/file-000.parquet"


def replace_column(root, key, values, type_=None):
    """Rewrite the data file with column `key` replaced by `values` (a list per row)."""
    path = data_file(root)
    table = pq.read_table(path)
    col = pa.array(values, type_) if type_ is not None else pa.array(values)
    pq.write_table(table.set_column(table.column_names.index(key), key, col), path)


def edit_info(root, change):
    path = root / "meta" / "info.json"
    info = json.loads(path.read_text())
    info = change(info)
    path.write_text(json.dumps(info))


def test_ragged_state_rows_are_refused_naming_column_episode_and_row(tmp_path):
    root = lerobot(tmp_path)
    rows = [list(r) for r in np.concatenate([e.qpos for e in native_episodes(2, steps=(6, 5), cameras=())])]
    rows[0] = [*rows[0], 0.5]  # 15 values
    rows[1] = rows[1][:13]  # 13 values: the total is still a multiple of 14
    replace_column(root, "observation.state", rows, pa.list_(pa.float64()))
    with pytest.raises(
        FileFormatError, match=r"'observation.state' of episode 0: row 0 has 15 values, info"
    ) as err:
        read_lerobot(root)
    assert "file-000.parquet" in str(err.value) and "declares 14" in str(err.value)
    features = json.loads((root / "meta" / "info.json").read_text())["features"]
    features["observation.state"].pop("shape")
    edit_info(root, lambda info: info | {"features": features})
    with pytest.raises(FileFormatError, match=r"episode 0: row 1 has 13 values, row 0 has 15; every row"):
        read_lerobot(root)  # no width declared: the rows are compared with the first


def test_ragged_rows_of_a_later_episode_name_it(tmp_path):
    root = lerobot(tmp_path)
    rows = [list(r) for r in np.concatenate([e.action for e in native_episodes(2, steps=(6, 5), cameras=())])]
    rows[8] = rows[8][:13]  # episode 1, its row 2
    rows[9] = [*rows[9], 1.0]
    replace_column(root, "action", rows, pa.list_(pa.float64()))
    with pytest.raises(
        FileFormatError, match=r"'action' of episode 1: row 2 has 13 values, info.json declares 14"
    ):
        read_lerobot(root)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda info: [], r"info\.json must hold a JSON object"),
        (lambda info: info | {"features": 5}, r"info\.json: features must be an object"),
        (lambda info: info | {"fps": "fast"}, r"info\.json: fps must be a positive number.*'fast'"),
        (lambda info: info | {"fps": 0}, r"fps must be a positive number"),
        (
            lambda info: info | {"data_path": "data/{nope}.parquet"},
            r"info\.json: data_path 'data/\{nope\}\.parquet' cannot be filled.*\{chunk_index\}",
        ),
        (lambda info: info | {"chunks_size": "many"}, r"chunks_size must be a positive integer"),
    ],
    ids=["list", "features-int", "fps-text", "fps-zero", "unknown-placeholder", "chunks-text"],
)
def test_malformed_info_json_names_the_key(tmp_path, change, message):
    root = lerobot(tmp_path)
    edit_info(root, change)
    with pytest.raises(FileFormatError, match=message):
        read_lerobot(root)


def test_text_cells_and_a_bme_of_8_values_are_refused(tmp_path):
    root = lerobot(tmp_path)
    replace_column(root, "observation.state", [["a"] * 14] * 11, pa.list_(pa.string()))
    with pytest.raises(FileFormatError, match=r"'observation.state' of episode 0 holds string values"):
        read_lerobot(root)
    root = write_lerobot_v3(native_episodes(2, steps=(6, 5), cameras=()), tmp_path / "ds2")
    replace_column(root, "observation.bme", [[1.0] * 8] * 11, pa.list_(pa.float64(), 8))
    with pytest.raises(FileFormatError, match=r"'observation.bme' of episode 0 has 8 values.*expected 9"):
        read_lerobot(root)


@pytest.mark.parametrize("width", [13, 1])
def test_a_state_that_does_not_fit_the_robot_is_refused_when_read(tmp_path, width):
    qpos, action = trajectory(8)
    write_episode(tmp_path / "e" / "episode_0000.hdf5", qpos[:, :width], action=action)
    with pytest.raises(
        FileFormatError, match=rf"/observations/qpos has {width} values per step, expected 14"
    ):
        load_recorded(tmp_path / "e")
    with pytest.raises(FileFormatError, match=rf"episode_0000\.hdf5: /observations/qpos has {width} values"):
        load_episode(tmp_path / "e" / "episode_0000.hdf5", robot="aloha")
    with pytest.raises(FileFormatError, match=r"expected 14 \(on robot 'nova2_xtrainer'"):
        load_training_episodes(tmp_path / "e", robot="nova2_xtrainer")


def test_an_action_of_13_values_is_refused_in_both_formats(tmp_path):
    qpos, action = trajectory(8)
    eps = [RecordedEpisode(qpos=qpos, action=action[:, :13], fps=10.0, source="ep0")]
    root = write_lerobot_v3(eps, tmp_path / "ds")
    with pytest.raises(FileFormatError, match=r"#episode0: action has 13 values per step, expected 14"):
        load_recorded(root)
    write_episode(tmp_path / "e" / "episode_0000.hdf5", qpos, action=action[:, :13])
    with pytest.raises(FileFormatError, match=r"/action has 13 values per step, expected 14"):
        load_recorded(tmp_path / "e")
    from manidp.data.layout import layout_width

    assert layout_width() == layout_width("aloha") == layout_width("nova2_xtrainer") == 14
    with pytest.raises(InvalidInputError, match="robot must be one of"):
        layout_width("r2d2")


def test_hdf5_fps_text_is_refused_naming_the_file(tmp_path):
    qpos, action = trajectory(8)
    path = write_episode(tmp_path / "e" / "episode_0000.hdf5", qpos, action=action)
    with h5py.File(path, "r+") as f:
        f.attrs["fps"] = "fast"
    for read in (load_recorded, hdf5_at_policy_rate, lambda p: read_qpos(p / "episode_0000.hdf5")):
        with pytest.raises(
            FileFormatError, match=r"episode_0000\.hdf5: the attribute 'fps' must be a positive"
        ):
            read(tmp_path / "e")


def test_episodes_of_different_action_widths_are_refused_by_the_writer(tmp_path):
    eps = native_episodes(2, steps=(6, 5), cameras=())
    eps[1].action = np.hstack([eps[1].action, np.zeros((5, 1))])
    with pytest.raises(InvalidInputError, match=r"ep1: action has 15 values per step, ep0 has 14 values"):
        write_lerobot_v3(eps, tmp_path / "ds")
    assert not (tmp_path / "ds").exists()
