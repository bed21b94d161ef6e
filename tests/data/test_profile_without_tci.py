"""`fit-bme` and `analyze` on real robot data with their defaults (issue 22): ALOHA HDF5 recordings
(50 Hz, no BME, no TCI) and a LeRobot v3.0 dataset made from them. Without TCI in any episode the
default selection takes all episodes and says so; with TCI in every one it is the paper's best five."""

import json

import h5py
import numpy as np
import pytest
import torch

from manidp.data import synthetic_joint_trajectory, write_episode
from manidp.data.expert_profile import fit_profile_from_episodes, load_profile_demos
from manidp.data.formats import load_recorded
from manidp.data.lerobot import write_lerobot_v3
from manidp.errors import FileFormatError
from manidp.learning import SPDGMM
from manidp.robot import DualArm
from tests.test_cli_errors import run


def write_aloha_recording(path, steps=60, seed=0):
    """As ALOHA's recorder writes an episode: 50 Hz without an fps attribute, qpos, qvel, effort,
    action; no BME, no TCI."""
    rng = np.random.default_rng(seed)
    qpos = synthetic_joint_trajectory(DualArm.aloha().home.numpy(), steps=steps, seed=seed)
    with h5py.File(path, "w") as f:
        f.attrs["sim"] = False
        f.attrs["compress"] = False
        f["/observations/qpos"] = qpos
        f["/observations/qvel"] = np.gradient(qpos, 0.02, axis=0)
        f["/observations/effort"] = np.zeros_like(qpos)
        f["/action"] = qpos + rng.normal(0, 0.002, qpos.shape)


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """(ALOHA folder of 3 recordings, LeRobot v3.0 dataset of the same episodes)."""
    root = tmp_path_factory.mktemp("real")
    (root / "aloha").mkdir()
    for k in range(3):
        write_aloha_recording(root / "aloha" / f"episode_{k}.hdf5", steps=60 + 10 * k, seed=k)
    lerobot = write_lerobot_v3(load_recorded(root / "aloha"), root / "lerobot", robot_type="aloha")
    return root / "aloha", lerobot


@pytest.mark.parametrize("which", [0, 1], ids=["aloha_hdf5", "lerobot"])
def test_fit_bme_defaults_use_all_episodes_when_the_data_has_no_tci(real, which, tmp_path, capsys):
    data, out = real[which], tmp_path / "profile.json"
    rc, stdout, stderr = run(["fit-bme", "--data", data, "--robot", "aloha", "--out", out], capsys)
    assert rc == 0, stderr
    assert stderr.strip() == "no TCI in the data: using all 3 episodes"
    summary = json.loads(stdout)
    assert summary["selection"] == "no TCI in the data: using all 3 episodes"
    assert len(summary["episodes"]) == 3 and summary["mean_tci"] == [None, None, None]
    assert summary["n_samples"] == 12 + 14 + 16  # 60, 70, 80 steps at 50 Hz, brought to 10 Hz
    assert summary["source"] == "actions" and 0.0 < summary["mra_mean"] <= 1.0
    model = SPDGMM.load(out)
    assert model.metadata["robot"] == "aloha" and len(model.metadata["episodes"]) == 3


def test_explicit_best_tci_still_needs_tci_and_points_to_all(real, tmp_path, capsys):
    argv = ["fit-bme", "--data", real[1], "--robot", "aloha", "--select", "best-tci:2"]
    rc, _, stderr = run([*argv, "--out", tmp_path / "p.json"], capsys)
    assert rc == 2 and "best-tci selection needs /observations/tci" in stderr and "--select all" in stderr
    assert len(stderr.strip().splitlines()) == 1 and not (tmp_path / "p.json").exists()
    first = fit_profile_from_episodes(real[0], "aloha", select="first:2", n_components=2)[2]
    assert first["selection"] == "first:2" and len(first["episodes"]) == 2


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """Native episodes as the simulator writes them: each with /observations/tci."""
    root = tmp_path_factory.mktemp("sim")
    arm = DualArm.aloha()
    for k, tci in enumerate([0.3, 0.9, 0.5, 0.8, 0.2, 0.7]):
        q = synthetic_joint_trajectory(arm.home.numpy(), steps=20, seed=k)
        extra = {
            "/observations/bme": arm.bam(torch.from_numpy(q)).numpy(),
            "/observations/tci": np.full(20, tci),
        }
        write_episode(root / f"episode_{k:04d}.hdf5", q, extra=extra)
    return root


def test_with_tci_in_every_episode_the_default_is_the_best_five(simulated):
    demos = load_profile_demos(simulated, robot="aloha")
    assert [f.name for f in demos.files] == [f"episode_{k:04d}.hdf5" for k in (0, 1, 2, 3, 5)]
    assert demos.selection == "best-tci:5: the 5 of 6 episodes with the highest mean TCI"


def test_a_folder_mixing_episodes_with_and_without_tci_is_refused_by_the_default(simulated, tmp_path, capsys):
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for k in range(2):
        (mixed / f"episode_{k:04d}.hdf5").write_bytes((simulated / f"episode_{k:04d}.hdf5").read_bytes())
    write_episode(mixed / "episode_0002.hdf5", synthetic_joint_trajectory(DualArm.aloha().home.numpy(), 20))
    with pytest.raises(FileFormatError, match=r"1 of 3 episodes carry no /observations/tci"):
        load_profile_demos(mixed, robot="aloha")
    rc, _, stderr = run(
        ["fit-bme", "--data", mixed, "--robot", "aloha", "--out", tmp_path / "p.json"], capsys
    )
    assert rc == 2 and "--select all" in stderr and len(stderr.strip().splitlines()) == 1
    assert len(load_profile_demos(mixed, robot="aloha", select="all").files) == 3


@pytest.mark.parametrize("which", [0, 1], ids=["aloha_hdf5", "lerobot"])
def test_analyze_a_real_recording_with_its_defaults(real, which, tmp_path, capsys):
    out = tmp_path / "an"
    rc, stdout, stderr = run(["analyze", "--data", real[which], "--index", "1", "--out", out], capsys)
    assert rc == 0, stderr
    assert "no --direction given: TCI along x, y and z" in stderr and len(stderr.strip().splitlines()) == 1
    summary = json.loads(stdout[: stdout.rindex("}") + 1])
    assert summary["robot"] == "aloha" and summary["steps"] == 70
    analysis = json.loads((out / "analysis.json").read_text())
    tci = np.asarray(analysis["tci"])
    assert tci.shape == (70,) and np.isfinite(tci).all() and (tci > 0).all() and (tci <= 1).all()
    for name in ("bme.csv", "ellipsoids.png", "eigenvalues.png"):
        assert (out / name).stat().st_size > 0


def test_analyze_one_recording_file(real, tmp_path, capsys):
    rc, _, stderr = run(["analyze", real[0] / "episode_0.hdf5", "--out", tmp_path / "an"], capsys)
    assert rc == 0, stderr
    assert json.loads((tmp_path / "an" / "analysis.json").read_text())["steps"] == 60


def test_fit_bme_profiles_the_torque_aware_ellipsoid_on_request(real, tmp_path, capsys):
    """--objective torque_bme fits J T^-2 J^T-type ellipsoids (joints weighted by their torque
    limits), named in the metadata, and differs from the plain BME's profile; without the robot it
    is refused in one line."""
    data = real[0]
    plain, torque = tmp_path / "plain.json", tmp_path / "torque.json"
    assert run(["fit-bme", "--data", data, "--robot", "aloha", "--out", plain], capsys)[0] == 0
    argv = ["fit-bme", "--data", data, "--robot", "aloha", "--objective", "torque_bme", "--out", torque]
    assert run(argv, capsys)[0] == 0
    a, b = SPDGMM.load(plain), SPDGMM.load(torque)
    assert a.metadata["objective"] == "bme" and b.metadata["objective"] == "torque_bme"
    t = np.linspace(0.0, 1.0, 5)
    assert not torch.allclose(a.regress(t)[0], b.regress(t)[0])
    rc, _, err = run(
        ["fit-bme", "--data", data, "--objective", "torque_bme", "--out", tmp_path / "x.json"], capsys
    )
    assert rc != 0 and "pass robot=" in err and err.count("\n") == 1
