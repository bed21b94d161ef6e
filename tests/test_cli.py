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
    ["synth-bme", "fit-bme", "demo", "synth-episode", "analyze", "demos", "validate-task", "render"],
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
