import json

import h5py
import numpy as np
import pytest

from manidp.cli import main
from manidp.data import read_qpos, synthetic_joint_trajectory, write_episode
from manidp.errors import FileFormatError
from manidp.eval.episode_analysis import AnalysisConfig, analyze_episode
from manidp.robot import DualArm


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    path = tmp_path_factory.mktemp("ep") / "episode.hdf5"
    qpos = synthetic_joint_trajectory(DualArm.aloha().home.numpy(), steps=30, seed=1)
    write_episode(path, qpos, attrs={"task": "synthetic"})
    return path


def test_episode_round_trip(episode):
    qpos, fps = read_qpos(episode)
    assert qpos.shape == (30, 14) and fps == 10.0
    assert 0.0 <= qpos[:, 6].min() and qpos[:, 6].max() <= 1.0
    with h5py.File(episode) as f:
        assert {"observations", "action"} <= set(f.keys())
        assert f["/observations/qvel"].shape == (30, 14)


@pytest.mark.parametrize("kind", ["bam", "brm"])
def test_analysis_writes_consistent_data_and_pictures(episode, tmp_path, kind):
    summary = analyze_episode(episode, tmp_path, AnalysisConfig(kind=kind))
    for name in ("bme.csv", "analysis.json", "ellipsoids.png", "eigenvalues.png"):
        assert (tmp_path / name).stat().st_size > 0
    data = json.loads((tmp_path / "analysis.json").read_text())
    arm = DualArm.aloha()
    qpos, _ = read_qpos(episode)
    expected = (arm.bam(qpos) if kind == "bam" else arm.brm(qpos)).numpy()
    assert np.allclose(np.array(data["bme"]), expected)
    assert 0 < summary["tci_min"] <= summary["tci_mean"] <= 1
    rows = (tmp_path / "bme.csv").read_text().splitlines()
    assert len(rows) == 31 and rows[0].startswith("step,t,m00")


def test_bad_episode_files(tmp_path):
    with h5py.File(tmp_path / "no_qpos.hdf5", "w") as f:
        f.create_dataset("/action", data=np.zeros((3, 14)))
    with pytest.raises(FileFormatError, match="lacks the dataset '/observations/qpos'"):
        read_qpos(tmp_path / "no_qpos.hdf5")
    (tmp_path / "junk.hdf5").write_text("nope")
    with pytest.raises(FileFormatError, match="not a readable HDF5"):
        read_qpos(tmp_path / "junk.hdf5")


def test_cli_synth_episode_and_analyze(tmp_path, capsys):
    ep = tmp_path / "nova.hdf5"
    assert main(["synth-episode", "--robot", "nova2_xtrainer", "--steps", "20", "--out", str(ep)]) == 0
    out = tmp_path / "analysis"
    code = main(
        [
            "analyze",
            str(ep),
            "--robot",
            "nova2_xtrainer",
            "--kind",
            "brm",
            "--direction",
            "1,0,0:force",
            "--out",
            str(out),
        ]
    )
    assert code == 0 and (out / "ellipsoids.png").exists()
    assert main(["analyze", str(tmp_path / "missing.hdf5"), "--out", str(out)]) == 2
    assert "no episode file" in capsys.readouterr().err
