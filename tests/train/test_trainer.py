import json

import pytest
import torch
from safetensors.torch import load_file

from manidp.data import synthetic_joint_trajectory, write_episode
from manidp.errors import FileFormatError, ResumeError
from manidp.policies.diffusion import DiffusionPolicy
from manidp.robot import DualArm
from manidp.train import TrainConfig, train
from manidp.train import trainer as trainer_module

TINY = {"down_dims": (16, 32), "step_embed_dim": 16}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("episodes")
    arm = DualArm.aloha()
    for k in range(4):
        q = synthetic_joint_trajectory(arm.home.numpy(), steps=25, seed=k)
        write_episode(
            root / f"episode_{k:04d}.hdf5",
            q,
            extra={"/observations/bme": arm.bam(torch.from_numpy(q)).numpy()},
        )
    return root


def _cfg(data, out, **kw):
    return TrainConfig(
        data=data,
        out=out,
        steps=12,
        batch_size=8,
        warmup_steps=2,
        checkpoint_every=6,
        log_every=3,
        val_fraction=0.25,
        policy_overrides=TINY,
        **kw,
    )


def test_training_writes_policy_metrics_and_checkpoint(data, tmp_path):
    policy = train(_cfg(data, tmp_path / "run"), progress=False)
    assert (tmp_path / "run" / "checkpoint" / "state.json").exists()
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [3, 6, 9, 12] and all("val_loss" in r for r in rows)
    loaded = DiffusionPolicy.from_pretrained(tmp_path / "run" / "policy")
    for (k, a), b in zip(policy.model.state_dict().items(), loaded.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), k


def test_resume_after_an_interruption_gives_the_same_weights(data, tmp_path, monkeypatch):
    train(_cfg(data, tmp_path / "straight"), progress=False)
    original = trainer_module._step_generator

    def interrupt(seed, step, rank=0):
        if step == 8:  # after the checkpoint of step 6
            raise KeyboardInterrupt
        return original(seed, step, rank)

    monkeypatch.setattr(trainer_module, "_step_generator", interrupt)
    with pytest.raises(KeyboardInterrupt):
        train(_cfg(data, tmp_path / "resumed"), progress=False)
    monkeypatch.setattr(trainer_module, "_step_generator", original)
    assert json.loads((tmp_path / "resumed" / "checkpoint" / "state.json").read_text())["step"] == 6
    train(_cfg(data, tmp_path / "resumed"), resume=True, progress=False)
    for name in ("model.safetensors", "ema.safetensors"):
        a = load_file(str(tmp_path / "straight" / "checkpoint" / name))
        b = load_file(str(tmp_path / "resumed" / "checkpoint" / name))
        assert all(torch.equal(a[k], b[k]) for k in a), name


def test_resume_refuses_other_runs(data, tmp_path):
    with pytest.raises(FileFormatError, match="nothing to resume"):
        train(_cfg(data, tmp_path / "none"), resume=True, progress=False)
    train(_cfg(data, tmp_path / "run"), progress=False)
    with pytest.raises(ResumeError, match=r"other settings .*policy_overrides"):
        cfg = _cfg(data, tmp_path / "run")
        cfg.policy_overrides = {"down_dims": (16, 48), "step_embed_dim": 16}
        train(cfg, resume=True, progress=False)
