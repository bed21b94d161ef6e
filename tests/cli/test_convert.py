"""`manidp convert` (issue 21): a non-empty --out is refused unless --overwrite, which replaces its
whole contents once the new data is complete; ragged or mis-sized data is refused with one line."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from manidp.cli import main
from manidp.data.episodes import read_qpos, write_episode
from manidp.data.lerobot import write_lerobot_v3
from manidp.data.recorded import RecordedEpisode


def run(argv, capsys):
    """(exit status, stdout, stderr) of `manidp ARGV`."""
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def episodes_folder(folder, n, seed=0, width=14):
    rng = np.random.default_rng(seed)
    for k in range(n):
        q = np.cumsum(rng.normal(0, 0.01, (8, 14)), axis=0)
        write_episode(folder / f"episode_{k:04d}.hdf5", q[:, :width], action=q, attrs={"task": f"seed{seed}"})
    return folder


def one_error_line(rc, err):
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_a_folder_of_episodes_is_not_overwritten(tmp_path, capsys):
    src = episodes_folder(tmp_path / "three", 3, seed=1)
    out = episodes_folder(tmp_path / "five", 5, seed=2)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    rc, _, err = run(["convert", "--data", src, "--to", "hdf5", "--out", out], capsys)
    line = one_error_line(rc, err)
    assert f"--out {out} is not empty" in line and "--overwrite" in line
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing touched
    rc, _, err = run(["convert", "--data", src, "--to", "lerobot", "--out", out], capsys)
    assert "is not empty" in one_error_line(rc, err)


def test_overwrite_replaces_the_whole_contents(tmp_path, capsys):
    src = episodes_folder(tmp_path / "three", 3, seed=1)
    out = episodes_folder(tmp_path / "five", 5, seed=2)
    rc, printed, _ = run(["convert", "--data", src, "--to", "hdf5", "--out", out, "--overwrite"], capsys)
    assert rc == 0 and "converted 3 episodes" in printed
    assert sorted(p.name for p in out.iterdir()) == [f"episode_{k:04d}.hdf5" for k in range(3)]
    for k in range(3):
        np.testing.assert_array_equal(
            read_qpos(out / f"episode_{k:04d}.hdf5")[0], read_qpos(src / f"episode_{k:04d}.hdf5")[0]
        )
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries left
    rc, _, _ = run(["convert", "--data", src, "--to", "lerobot", "--out", out, "--overwrite"], capsys)
    assert rc == 0 and sorted(p.name for p in out.iterdir()) == ["data", "meta"]
    rc, _, err = run(["convert", "--data", out, "--to", "hdf5", "--out", out, "--overwrite"], capsys)
    assert "would delete the input" in one_error_line(rc, err)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert run(["convert", "--data", src, "--to", "hdf5", "--out", empty], capsys)[0] == 0


def test_a_failed_overwrite_keeps_the_old_contents(tmp_path, capsys, monkeypatch):
    import manidp.cli.conversion as conversion

    src = episodes_folder(tmp_path / "three", 3, seed=1)
    out = episodes_folder(tmp_path / "five", 5, seed=2)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    calls = []

    def dies(e, path):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device", str(path))
        real(e, path)

    real = conversion._write_native
    monkeypatch.setattr(conversion, "_write_native", dies)
    rc, _, err = run(["convert", "--data", src, "--to", "hdf5", "--out", out, "--overwrite"], capsys)
    assert "No space left" in one_error_line(rc, err)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def ragged_dataset(tmp_path):
    q = np.cumsum(np.random.default_rng(0).normal(0, 0.01, (6, 14)), axis=0)
    root = write_lerobot_v3([RecordedEpisode(qpos=q, action=q, fps=10.0, source="e")], tmp_path / "ds")
    path = root / "data/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    rows = [list(r) for r in q]
    rows[0], rows[1] = [*rows[0], 0.25], rows[1][:13]  # 15 and 13 values
    col = pa.array(rows, pa.list_(pa.float64()))
    pq.write_table(
        table.set_column(table.column_names.index("observation.state"), "observation.state", col), path
    )
    return root


def test_ragged_lerobot_rows_are_refused_by_convert_and_train(tmp_path, capsys):
    root = ragged_dataset(tmp_path)
    rc, _, err = run(["convert", "--data", root, "--to", "hdf5", "--out", tmp_path / "out"], capsys)
    line = one_error_line(rc, err)
    assert "column 'observation.state' of episode 0: row 0 has 15 values, info.json declares 14" in line
    assert not (tmp_path / "out").exists()
    rc, _, err = run(
        ["train", "--data", root, "--out", tmp_path / "run", "--steps", "1", "--robot", "aloha"], capsys
    )
    assert "row 0 has 15 values" in one_error_line(rc, err)
    rc, _, err = run(["train", "--policy", "gmr", "--data", root, "--out", tmp_path / "gmr"], capsys)
    assert "row 0 has 15 values" in one_error_line(rc, err)


@pytest.mark.parametrize("width", [13, 1])
def test_a_state_of_the_wrong_width_is_refused_by_convert_and_train(tmp_path, capsys, width):
    src = episodes_folder(tmp_path / "eps", 2, width=width)
    rc, _, err = run(["convert", "--data", src, "--to", "lerobot", "--out", tmp_path / "ds"], capsys)
    assert f"/observations/qpos has {width} values per step, expected 14" in one_error_line(rc, err)
    rc, _, err = run(
        ["train", "--data", src, "--out", tmp_path / "run", "--steps", "1", "--robot", "aloha"], capsys
    )
    assert f"has {width} values per step, expected 14" in one_error_line(rc, err)
    rc, _, err = run(["train", "--policy", "gmr", "--data", src, "--out", tmp_path / "gmr"], capsys)
    assert f"has {width} values per step, expected 14" in one_error_line(rc, err)
    assert not (tmp_path / "gmr" / "policy").exists()


def test_info_json_that_is_a_list_gives_one_line(tmp_path, capsys):
    root = ragged_dataset(tmp_path)
    (root / "meta" / "info.json").write_text(json.dumps([]))
    rc, _, err = run(["convert", "--data", root, "--to", "hdf5", "--out", tmp_path / "out"], capsys)
    assert "info.json must hold a JSON object" in one_error_line(rc, err)


def test_hdf5_action_widths_that_differ_and_a_text_fps_give_one_line(tmp_path, capsys):
    import h5py

    src = episodes_folder(tmp_path / "eps", 2)
    q = np.zeros((8, 14))
    write_episode(src / "episode_0001.hdf5", q, action=np.zeros((8, 15)))
    rc, _, err = run(["convert", "--data", src, "--to", "lerobot", "--out", tmp_path / "ds"], capsys)
    line = one_error_line(rc, err)
    assert "episode_0001.hdf5: /action has 15 values per step, expected 14" in line
    write_episode(src / "episode_0001.hdf5", q, action=q)
    with h5py.File(src / "episode_0001.hdf5", "r+") as f:
        f.attrs["fps"] = "fast"
    rc, _, err = run(["convert", "--data", src, "--to", "lerobot", "--out", tmp_path / "ds"], capsys)
    assert "episode_0001.hdf5: the attribute 'fps' must be a positive number" in one_error_line(rc, err)
    assert not (tmp_path / "ds").exists()


def test_lerobot_to_lerobot_keeps_robot_type_and_names(tmp_path, capsys):
    src = episodes_folder(tmp_path / "eps", 2)
    assert (
        run(
            ["convert", "--data", src, "--to", "lerobot", "--robot", "aloha", "--out", tmp_path / "a"], capsys
        )[0]
        == 0
    )
    info = json.loads((tmp_path / "a" / "meta" / "info.json").read_text())
    assert info["robot_type"] == "aloha" and info["features"]["action"]["names"][0] == "left_waist"
    assert (
        run(["convert", "--data", tmp_path / "a", "--to", "lerobot", "--out", tmp_path / "b"], capsys)[0] == 0
    )
    again = json.loads((tmp_path / "b" / "meta" / "info.json").read_text())
    assert (
        again["robot_type"] == "aloha"
        and again["features"]["action"]["names"] == info["features"]["action"]["names"]
    )
    # names a LeRobot source gives its motors are kept, whatever the robot
    info["features"]["observation.state"]["names"] = [f"m{i}" for i in range(14)]
    info["robot_type"] = "my_bimanual"
    (tmp_path / "a" / "meta" / "info.json").write_text(json.dumps(info))
    assert (
        run(["convert", "--data", tmp_path / "a", "--to", "lerobot", "--out", tmp_path / "c"], capsys)[0] == 0
    )
    third = json.loads((tmp_path / "c" / "meta" / "info.json").read_text())
    assert third["robot_type"] == "my_bimanual" and third["features"]["observation.state"]["names"][3] == "m3"


def test_no_invented_features_in_either_direction(tmp_path, capsys):
    import h5py

    src = episodes_folder(tmp_path / "eps", 2)  # written without qvel: the file's qvel is derived and marked
    with h5py.File(src / "episode_0000.hdf5", "r") as f:
        assert f.attrs["qvel_derived"] and "/observations/object_state" not in f
    assert run(["convert", "--data", src, "--to", "lerobot", "--out", tmp_path / "lr"], capsys)[0] == 0
    features = json.loads((tmp_path / "lr" / "meta" / "info.json").read_text())["features"]
    assert "observation.velocity" not in features and "observation.object_state" not in features
    assert (
        run(["convert", "--data", tmp_path / "lr", "--to", "hdf5", "--out", tmp_path / "h5"], capsys)[0] == 0
    )
    with h5py.File(tmp_path / "h5" / "episode_0000.hdf5", "r") as f:
        assert f.attrs["qvel_derived"]  # ALOHA's readers need a qvel: derived, and says so
        assert "/observations/object_state" not in f and "/observations/bme" not in f
    assert (
        run(["convert", "--data", tmp_path / "h5", "--to", "lerobot", "--out", tmp_path / "lr2"], capsys)[0]
        == 0
    )
    again = json.loads((tmp_path / "lr2" / "meta" / "info.json").read_text())["features"]
    assert list(again) == list(features)
    np.testing.assert_array_equal(
        read_qpos(tmp_path / "h5" / "episode_0001.hdf5")[0], read_qpos(src / "episode_0001.hdf5")[0]
    )


def test_a_recorded_qvel_survives_both_ways(tmp_path, capsys):
    import h5py

    src = tmp_path / "eps"
    q = np.cumsum(np.random.default_rng(3).normal(0, 0.01, (8, 14)), axis=0)
    qvel = np.random.default_rng(4).normal(size=(8, 14))
    write_episode(src / "episode_0000.hdf5", q, qvel=qvel, action=q)
    assert run(["convert", "--data", src, "--to", "lerobot", "--out", tmp_path / "lr"], capsys)[0] == 0
    assert (
        run(["convert", "--data", tmp_path / "lr", "--to", "hdf5", "--out", tmp_path / "h5"], capsys)[0] == 0
    )
    with h5py.File(tmp_path / "h5" / "episode_0000.hdf5", "r") as f:
        assert "qvel_derived" not in f.attrs
        np.testing.assert_array_equal(f["/observations/qvel"][()], qvel)  # bit-exact through the float64 copy
