import json
import subprocess
import sys

import pytest

from manidp.cli import build_parser, main
from manidp.learning import SPDGMM


def test_synth_then_fit(tmp_path, capsys):
    npz = tmp_path / "demos.npz"
    assert (
        main(["synth-bme", "--scenario", "gentle", "--demos", "3", "--steps", "40", "--out", str(npz)]) == 0
    )
    model = tmp_path / "profile.json"
    plot = tmp_path / "profile.png"
    capsys.readouterr()
    assert main(["fit-bme", "--npz", str(npz), "--out", str(model), "--plot", str(plot)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert 0.5 < summary["mra_mean"] <= 1.0 and summary["non_spd_steps"] == 0
    assert SPDGMM.load(model).n_components == 5 and plot.exists()


def test_fit_reports_bad_input_clearly(tmp_path, capsys):
    assert main(["fit-bme", "--npz", str(tmp_path / "nope.npz"), "--out", str(tmp_path / "m.json")]) == 2
    assert "no demonstration file" in capsys.readouterr().err


@pytest.mark.parametrize(
    "command",
    ["bench", "synth-bme", "fit-bme", "demo", "synth-episode", "analyze", "demos", "validate-task", "render"],
)
def test_every_command_has_help(command):
    parser = build_parser()
    with pytest.raises(SystemExit) as exc:
        parser.parse_args([command, "--help"])
    assert exc.value.code == 0


def test_console_script_runs():
    out = subprocess.run(
        [sys.executable, "-m", "manidp.cli", "--version"], capture_output=True, text=True, check=True
    )
    assert out.stdout.startswith("manidp ")


def test_convert_round_trip_and_train_gmr(tmp_path):
    import h5py
    import numpy as np

    from manidp.cli import main
    from manidp.data import synthetic_joint_trajectory
    from manidp.data.episodes import write_episode
    from manidp.robot import DualArm

    home = DualArm.aloha().home.numpy()
    for k in range(3):
        q = synthetic_joint_trajectory(home, steps=20, seed=k)
        write_episode(tmp_path / "d" / f"episode_{k:04d}.hdf5", q, action=q + 0.01, attrs={"task": "demo"})
    assert (
        main(["convert", "--data", str(tmp_path / "d"), "--to", "lerobot", "--out", str(tmp_path / "lr")])
        == 0
    )
    assert (
        main(["convert", "--data", str(tmp_path / "lr"), "--to", "hdf5", "--out", str(tmp_path / "back")])
        == 0
    )
    for k in range(3):
        with (
            h5py.File(tmp_path / "d" / f"episode_{k:04d}.hdf5") as a,
            h5py.File(tmp_path / "back" / f"episode_{k:04d}.hdf5") as b,
        ):
            assert np.array_equal(a["/observations/qpos"][:], b["/observations/qpos"][:])
            assert np.array_equal(a["/action"][:], b["/action"][:])
    assert (
        main(["train", "--policy", "gmr", "--data", str(tmp_path / "back"), "--out", str(tmp_path / "g")])
        == 0
    )
    assert (tmp_path / "g" / "policy" / "config.json").exists()
