"""Each script of examples/ runs on generated data in the recorders' own formats."""

import json
import subprocess
import sys
from pathlib import Path

import h5py
import pytest
import torch

from manidp.data import synthetic_joint_trajectory
from manidp.data.dataset import EpisodeWindows
from manidp.data.formats import load_training_episodes
from manidp.data.lerobot import write_lerobot_v3
from manidp.data.recorded import RecordedEpisode
from manidp.policies.diffusion import DiffusionConfig, DiffusionPolicy
from manidp.robot import DualArm

EXAMPLES = Path(__file__).parents[2] / "examples"


@pytest.fixture(scope="module")
def aloha_folder(tmp_path_factory):
    """Three 50 Hz episodes as ALOHA's recorder writes them (no BMEs, no fps attribute)."""
    root = tmp_path_factory.mktemp("aloha")
    home = DualArm.aloha().home.numpy()
    for k in range(3):
        q = synthetic_joint_trajectory(home, steps=150, seed=k)
        with h5py.File(root / f"episode_{k}.hdf5", "w") as f:
            f.attrs["sim"] = False
            f["/observations/qpos"] = q
            f["/observations/qvel"] = q  # X-Trainer style
            f["/action"] = q
    return root


def run(script: str, *args: str) -> str:
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_analyze_a_lerobot_episode(aloha_folder, tmp_path):
    eps = [
        RecordedEpisode(qpos=e.qpos, action=e.action, fps=10.0, source=str(e.path))
        for e in load_training_episodes(aloha_folder, robot="aloha")
    ]
    dataset = write_lerobot_v3(eps, tmp_path / "lerobot")
    out = run(
        "analyze_real_episode.py", "--data", str(dataset), "--episode", "1", "--out", str(tmp_path / "a")
    )
    assert "30 steps at 10 Hz" in out
    summary = json.loads((tmp_path / "a" / "analysis.json").read_text())
    assert summary["steps"] == 30 and (tmp_path / "a" / "ellipsoids.png").stat().st_size > 0


def test_fit_a_profile(aloha_folder, tmp_path):
    out = run(
        "fit_profile.py",
        "--data",
        str(aloha_folder),
        "--kind",
        "brm",
        "--demos",
        "3",
        "--out",
        str(tmp_path / "p.json"),
    )
    scores = [float(s) for s in out.split("MRA ")[1].split(", ")]
    assert len(scores) == 3 and all(0.0 < s <= 1.0 for s in scores)  # three unrelated random demos
    assert json.loads((tmp_path / "p.json").read_text())["metadata"]["kind"] == "brm"


def test_serve_and_act(aloha_folder, tmp_path):
    data = EpisodeWindows(load_training_episodes(aloha_folder, robot="aloha"))
    torch.manual_seed(0)
    tiny = DiffusionConfig(
        down_dims=(8, 16), step_embed_dim=8, obs_dims={"qpos": 14, "bme_log": 6, "object_state": 0}
    )
    DiffusionPolicy(tiny, DiffusionPolicy.fit_normalizers(data)).save_pretrained(tmp_path / "policy")
    out = run("serve_and_act.py", "--policy", str(tmp_path / "policy"), "--steps", "10")
    assert out.startswith("10 actions from dp over localhost")


def test_train_a_policy(aloha_folder, tmp_path):
    out = run(
        "train_policy.py",
        "--data",
        str(aloha_folder),
        "--out",
        str(tmp_path / "t"),
        "--steps",
        "4",
        "--batch-size",
        "8",
        "--down-dims",
        "8,16",
    )
    assert out.startswith("trained dp for 4 steps")
    assert (tmp_path / "t" / "train" / "policy" / "model.safetensors").exists()
