import json

import numpy as np
import pytest
import torch

from manidp.cli import main
from manidp.data import synthetic_joint_trajectory, write_episode
from manidp.data.expert_profile import fit_expert_profile, load_profile_demos, reproduction_mra
from manidp.errors import FileFormatError, InvalidInputError
from manidp.learning import SPDGMM
from manidp.robot import DualArm

TCI = [0.3, 0.9, 0.5, 0.8]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("expert")
    arm = DualArm.aloha()
    for k, tci in enumerate(TCI):
        q = synthetic_joint_trajectory(arm.home.numpy(), steps=20 + 5 * k, seed=k)
        extra = {
            "/observations/bme": arm.bam(torch.from_numpy(q)).numpy(),
            "/observations/tci": np.full(len(q), tci),
        }
        write_episode(root / f"episode_{k:04d}.hdf5", q, extra=extra)
    write_episode(root / "no_tci.hdf5", synthetic_joint_trajectory(arm.home.numpy(), steps=20, seed=9))
    return root


def test_best_tci_needs_tci_in_every_file(folder):
    with pytest.raises(FileFormatError, match="tci"):
        load_profile_demos(folder, robot="aloha", select="best-tci:2")


def test_selection_rules_and_profile(tmp_path, folder):
    names = [f"episode_{k:04d}.hdf5" for k in range(4)]
    demos = load_profile_demos(folder, robot="aloha", episodes=names)
    assert [f.name for f in demos.files] == names and demos.mean_tci == pytest.approx(TCI)
    # t = step / fps seconds; BMEs computed from qpos equal the stored ones
    assert np.allclose(demos.t[1], np.arange(25) * 0.1)
    stored = load_profile_demos(folder, robot=None, episodes=names)
    assert demos.source == "actions" and stored.source == "qpos"  # without a robot: the stored BMEs
    assert all(np.allclose(a, b, atol=1e-12) for a, b in zip(demos.bme, stored.bme, strict=True))
    first = load_profile_demos(folder, robot="aloha", select="first:2")
    assert [f.name for f in first.files] == names[:2]
    model = fit_expert_profile(demos, n_components=3)
    assert model.metadata["kind"] == "bam" and model.metadata["episodes"] == names
    scores = reproduction_mra(model, demos)
    assert len(scores) == 4 and all(0.5 < s <= 1.0 for s in scores)
    model.save(tmp_path / "p.json")
    assert SPDGMM.load(tmp_path / "p.json").metadata == model.metadata
    with pytest.raises(InvalidInputError, match="select"):
        load_profile_demos(folder, select="best:3")
    with pytest.raises(InvalidInputError, match="not in"):
        load_profile_demos(folder, episodes=["nope"])


def test_cli_fit_bme_from_episodes_picks_the_highest_tci(tmp_path, folder, capsys):
    sub = tmp_path / "eps"
    sub.mkdir()
    for k in range(4):
        (sub / f"episode_{k:04d}.hdf5").write_bytes((folder / f"episode_{k:04d}.hdf5").read_bytes())
    out = tmp_path / "profile.json"
    code = main(
        [
            "fit-bme",
            "--data",
            str(sub),
            "--robot",
            "aloha",
            "--kind",
            "brm",
            "--select",
            "best-tci:2",
            "--components",
            "2",
            "--out",
            str(out),
            "--plot",
            str(tmp_path / "p.png"),
        ]
    )
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes"] == ["episode_0001.hdf5", "episode_0003.hdf5"]  # TCI 0.9 and 0.8
    assert 0.0 < summary["mra_mean"] <= 1.0 and (tmp_path / "p.png").exists()
    assert SPDGMM.load(out).metadata["kind"] == "brm"


def test_profile_sources_actions_and_time_shift(tmp_path):
    """source 'actions' gives the BMEs of /action, 'qpos' with shift N those of qpos[i + N] at time i;
    the fitted profile's metadata names both."""
    arm = DualArm.aloha()
    q = synthetic_joint_trajectory(arm.home.numpy(), steps=24, seed=3)
    action = np.roll(q, -1, axis=0)  # the setpoint of step i is reached at step i + 1
    action[-1] = q[-1]
    action[:, [1, 8]] += 0.05  # and held 0.05 rad beyond it at the shoulders (a push's servo offset)
    write_episode(tmp_path / "episode_0000.hdf5", q, action=action)
    bam = lambda x: arm.bam(torch.from_numpy(x)).numpy()  # noqa: E731
    names = ["episode_0000"]
    acts = load_profile_demos(tmp_path, "aloha", episodes=names, source="actions")
    assert acts.source == "actions" and acts.shift == 0
    assert np.allclose(acts.bme[0], bam(action)) and not np.allclose(acts.bme[0], bam(q))
    shifted = load_profile_demos(tmp_path, "aloha", episodes=names, source="qpos", shift=2)
    assert len(shifted.t[0]) == 22 and np.allclose(shifted.t[0], np.arange(22) * 0.1)
    assert np.allclose(shifted.bme[0], bam(q)[2:])
    plain = load_profile_demos(tmp_path, "aloha", episodes=names, source="qpos")
    default = load_profile_demos(tmp_path, "aloha", episodes=names)  # the default: the actions
    assert default.source == "actions" and np.allclose(default.bme[0], acts.bme[0])
    assert np.allclose(plain.bme[0], bam(q))
    # the shift brings the measured BMEs toward the actions' (the roll), not all the way (the offset)
    d_plain = np.abs(plain.bme[0][:-1] - acts.bme[0][:-1]).sum()
    d_shift = np.abs(
        load_profile_demos(tmp_path, "aloha", episodes=names, shift=1).bme[0] - acts.bme[0][:-1]
    ).sum()
    assert d_shift < d_plain
    model = fit_expert_profile(acts, n_components=2)
    assert model.metadata["source"] == "actions" and model.metadata["shift"] == 0
    assert fit_expert_profile(shifted, n_components=2).metadata["shift"] == 2
    with pytest.raises(InvalidInputError, match="robot"):
        load_profile_demos(tmp_path, None, episodes=names, source="actions")
    with pytest.raises(InvalidInputError, match="source"):
        load_profile_demos(tmp_path, "aloha", episodes=names, source="setpoints")
    for bad in (-1, 1.5, True):
        with pytest.raises(InvalidInputError, match="shift"):
            load_profile_demos(tmp_path, "aloha", episodes=names, shift=bad)
    with pytest.raises(FileFormatError, match="shift"):
        load_profile_demos(tmp_path, "aloha", episodes=names, shift=24)
