"""`manidp train` reads every format through one `--data`: native episodes, ALOHA recordings at
50 Hz (brought to 10 Hz) and LeRobot datasets; and logs to TensorBoard beside metrics.jsonl."""

import h5py
import numpy as np
import pytest
import torch

from manidp.cli import main
from manidp.data import synthetic_joint_trajectory, write_episode
from manidp.data.formats import hdf5_at_policy_rate, load_recorded
from manidp.data.lerobot import write_lerobot_v3
from manidp.robot import DualArm
from manidp.train import TrainConfig, train
from manidp.train.trainer import _read_episodes

TINY = {"down_dims": (16, 32), "step_embed_dim": 16}


@pytest.fixture(scope="module")
def native(tmp_path_factory):
    root = tmp_path_factory.mktemp("native")
    arm = DualArm.aloha()
    for k in range(3):
        q = synthetic_joint_trajectory(arm.home.numpy(), steps=20, seed=k)
        write_episode(
            root / f"episode_{k:04d}.hdf5",
            q,
            extra={
                "/observations/bme": arm.bam(torch.from_numpy(q)).numpy(),
                "/observations/object_state": np.full((20, 3), 0.1 * k),
            },
        )
    return root


def _cfg(data, out, **kw):
    return TrainConfig(
        data=data, out=out, steps=6, batch_size=8, warmup_steps=1, checkpoint_every=6, log_every=2,
        val_fraction=0.34, policy_overrides=TINY, **kw,
    )  # fmt: skip


def test_a_lerobot_copy_trains_exactly_like_the_native_episodes(native, tmp_path):
    lerobot = write_lerobot_v3(load_recorded(native), tmp_path / "ds", robot_type="aloha")
    a = train(_cfg(native, tmp_path / "a"), progress=False)
    b = train(_cfg(lerobot, tmp_path / "b"), progress=False)
    for (k, x), y in zip(a.model.state_dict().items(), b.model.state_dict().values(), strict=True):
        assert torch.equal(x, y), k


def test_aloha_recordings_are_brought_to_the_policy_rate(native, tmp_path):
    folder = tmp_path / "aloha"
    folder.mkdir()
    arm = DualArm.aloha()
    q = synthetic_joint_trajectory(arm.home.numpy(), steps=50, seed=3)
    with h5py.File(folder / "episode_0.hdf5", "w") as f:  # as the recorder writes it: 50 Hz, no fps, no BME
        f["/observations/qpos"] = q
        f["/observations/qvel"] = np.gradient(q, 0.02, axis=0)
        f["/action"] = q
    assert hdf5_at_policy_rate(native) and not hdf5_at_policy_rate(folder)
    (episode,) = _read_episodes(_cfg(folder, tmp_path / "r", robot="aloha"), ())
    assert len(episode.qpos) == 10  # 50 steps at 50 Hz -> 10 at 10 Hz
    np.testing.assert_allclose(episode.bme, arm.bam(torch.from_numpy(episode.qpos)).numpy())


def test_tensorboard_gets_the_metrics_rows(native, tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    train(_cfg(native, tmp_path / "run", log="tensorboard"), progress=False)
    (logdir,) = (tmp_path / "run" / "tensorboard").iterdir()
    events = EventAccumulator(str(logdir))
    events.Reload()
    assert [e.step for e in events.Scalars("loss")] == [2, 4, 6]
    rows = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert len(rows) == 3


def test_cli_train_and_analyze_take_any_format(native, tmp_path, capsys):
    lerobot = write_lerobot_v3(load_recorded(native), tmp_path / "ds", robot_type="aloha")
    rc = main(["analyze", "--data", str(lerobot), "--index", "2", "--out", str(tmp_path / "an")])
    assert rc == 0 and (tmp_path / "an" / "bme.csv").exists()
    rc = main(["analyze", "--data", str(lerobot), "--index", "3", "--out", str(tmp_path / "an2")])
    assert rc == 2 and "holds 3 episodes" in capsys.readouterr().err
    rc = main(["train", "--data", str(lerobot), "--policy", "gmr", "--out", str(tmp_path / "gmr")])
    assert rc == 0 and (tmp_path / "gmr" / "policy" / "config.json").exists()


def test_a_tracker_without_its_package_is_refused_before_any_step(native, tmp_path, capsys):
    import importlib.util

    if importlib.util.find_spec("wandb") is not None:
        pytest.skip("wandb is installed here")
    rc = main(["train", "--data", str(native), "--log", "wandb", "--out", str(tmp_path / "run")])
    assert rc == 2 and "pip install" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_fit_bme_takes_a_lerobot_dataset_and_a_profile_source(native, tmp_path, capsys):
    """The same episodes as native files and as a LeRobot copy give the same profile; the
    actions' profile differs from the measured positions' where they differ."""
    import json

    lerobot = write_lerobot_v3(load_recorded(native), tmp_path / "ds", robot_type="aloha")
    common = ["fit-bme", "--robot", "aloha", "--select", "all", "--components", "2"]
    for name, data in (("native", native), ("lerobot", lerobot)):
        assert main([*common, "--data", str(data), "--out", str(tmp_path / f"{name}.json")]) == 0
    capsys.readouterr()
    assert main([*common, "--data", str(lerobot), "--source", "actions", "--shift", "1",
                 "--out", str(tmp_path / "actions.json")]) == 0  # fmt: skip
    summary = json.loads(capsys.readouterr().out)
    assert summary["source"] == "actions" and summary["shift"] == 1
    from manidp.learning import SPDGMM

    a, b = SPDGMM.load(tmp_path / "native.json"), SPDGMM.load(tmp_path / "lerobot.json")
    grid = np.linspace(0, 1.9, 5)
    np.testing.assert_allclose(a.regress(grid)[0], b.regress(grid)[0], rtol=1e-9, atol=1e-12)


def test_train_threads_caps_this_process(native, tmp_path):
    before = torch.get_num_threads()
    try:
        rc = main(
            [
                "train",
                "--data",
                str(native),
                "--policy",
                "gmr",
                "--threads",
                "1",
                "--out",
                str(tmp_path / "g"),
            ]
        )
        assert rc == 0 and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
