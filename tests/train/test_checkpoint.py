"""Checkpoint crash recovery, resume checks and metrics rows of `manidp.train` (issue 10).

Kills are simulated by making a chosen file operation of the checkpoint writer raise
KeyboardInterrupt (what a SIGKILL leaves on disk at that point is the same: the operations before
it done, none after)."""

import json
import math
import shutil

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from manidp.data import write_episode
from manidp.errors import FileFormatError, InvalidInputError, ResumeError
from manidp.train import TrainConfig, train
from manidp.train import checkpoint as ckpt_io
from tests.train.test_trainer import _cfg
from tests.train.test_trainer import data as data


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """One thread for the module (the machine's cores are shared; and the weights of a straight and
    a resumed run are compared bit for bit, which needs the same thread count)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def straight(data, tmp_path_factory):
    """An uninterrupted run: the reference for every resumed one."""
    out = tmp_path_factory.mktemp("straight") / "run"
    train(_cfg(data, out), progress=False)
    return out


def _same_weights(a, b):
    for name in ("model.safetensors", "ema.safetensors"):
        x, y = load_file(str(a / "checkpoint" / name)), load_file(str(b / "checkpoint" / name))
        assert x.keys() == y.keys() and all(torch.equal(x[k], y[k]) for k in x), name
    x, y = (
        load_file(str(a / "policy" / "model.safetensors")),
        load_file(str(b / "policy" / "model.safetensors")),
    )
    assert all(torch.equal(x[k], y[k]) for k in x)


def _rows(out):
    return [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]


def _kill_on(monkeypatch, module_attr, owner, predicate):
    """Make owner.module_attr raise KeyboardInterrupt on the first call where predicate(*args) holds."""
    original = getattr(owner, module_attr)
    fired = []

    def wrapped(*args, **kw):
        if not fired and predicate(*args):
            fired.append(args)
            raise KeyboardInterrupt
        return original(*args, **kw)

    monkeypatch.setattr(owner, module_attr, wrapped)
    return fired


def _step_of_tmp(args):
    src = str(args[0])
    return src.endswith("checkpoint.tmp") and json.loads((args[0] / "state.json").read_text())["step"] == 12


@pytest.mark.parametrize(
    "where",
    [
        "between_renames",  # checkpoint -> .old done, .tmp -> checkpoint not: no `checkpoint` at all
        "removing_old",  # a partial .old left next to the new complete checkpoint
        "writing_tmp",  # the .tmp of step 12 half written
    ],
)
def test_killed_checkpoint_save_resumes_to_the_uninterrupted_result(
    data, straight, tmp_path, monkeypatch, where
):
    out = tmp_path / "run"
    if where == "between_renames":
        fired = _kill_on(monkeypatch, "replace", ckpt_io.os, lambda src, dst: _step_of_tmp((src, dst)))
    elif where == "removing_old":

        def partial_remove(path, *a, **kw):
            (path / "model.safetensors").unlink()  # rmtree got this far
            raise KeyboardInterrupt

        calls = {"n": 0}
        original = ckpt_io.shutil.rmtree

        def rmtree(path, *a, **kw):
            if str(path).endswith("checkpoint.old") and (path / "state.json").exists():
                calls["n"] += 1
                if calls["n"] == 1 and json.loads((path / "state.json").read_text())["step"] == 6:
                    return partial_remove(path)
            return original(path, *a, **kw)

        monkeypatch.setattr(ckpt_io.shutil, "rmtree", rmtree)
        fired = [1]
    else:
        fired = _kill_on(
            monkeypatch,
            "save",
            ckpt_io.torch,
            lambda obj, path: (
                "checkpoint.tmp" in str(path)
                and obj["state"]
                and max(int(s["step"]) for s in obj["state"].values()) == 12
            ),
        )
    with pytest.raises(KeyboardInterrupt):
        cfg = _cfg(data, out)
        cfg.checkpoint_every = 6
        train(cfg, progress=False)
        raise AssertionError("no kill")  # pragma: no cover
    monkeypatch.undo()
    assert fired
    ckpt = out / "checkpoint"
    if where == "between_renames":
        assert not ckpt.exists() and ckpt_io.complete_step(ckpt.with_name("checkpoint.tmp")) == 12
    elif where == "removing_old":
        assert ckpt_io.complete_step(ckpt) == 12 and ckpt.with_name("checkpoint.old").exists()
    else:
        assert ckpt_io.complete_step(ckpt) == 6 and ckpt.with_name("checkpoint.tmp").exists()
    # a rerun without --resume refuses the folder (the checkpoint is not silently replaced)
    with pytest.raises(ResumeError, match="--resume"):
        train(_cfg(data, out), progress=False)
    train(_cfg(data, out), resume=True, progress=False)
    assert not ckpt.with_name("checkpoint.old").exists() and not ckpt.with_name("checkpoint.tmp").exists()
    _same_weights(straight, out)
    assert [r["step"] for r in _rows(out)] == [3, 6, 9, 12]  # nothing lost, nothing duplicated
    assert _rows(out) == _rows(straight)


def test_leftover_old_folder_never_blocks_a_save(straight, tmp_path):
    ckpt = tmp_path / "checkpoint"
    shutil.copytree(straight / "checkpoint", ckpt)
    old = tmp_path / "checkpoint.old"
    shutil.copytree(straight / "checkpoint", old)  # a run killed while removing .old left it
    (old / "ema.safetensors").unlink()
    state = json.loads((ckpt / "state.json").read_text())
    tensors = load_file(str(ckpt / "model.safetensors"))
    optim = ckpt_io.load_optimizer_state(ckpt / "optimizer.pt")
    for step in (13, 14):
        ckpt_io.save_checkpoint(ckpt, tensors, tensors, optim, {**state, "step": step})
        assert not old.exists() and ckpt_io.complete_step(ckpt) == step
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]


def test_resume_cuts_metrics_back_to_the_checkpoint_and_refuses_changed_settings(
    data, straight, tmp_path, monkeypatch
):
    out = tmp_path / "run"
    from manidp.train import trainer as trainer_module

    original = trainer_module._step_generator

    def interrupt(seed, step, rank=0):
        if step == 10:  # after the rows of steps 3, 6, 9 and the checkpoint of step 6
            raise KeyboardInterrupt
        return original(seed, step, rank)

    monkeypatch.setattr(trainer_module, "_step_generator", interrupt)
    with pytest.raises(KeyboardInterrupt):
        train(_cfg(data, out), progress=False)
    monkeypatch.undo()
    assert [r["step"] for r in _rows(out)] == [3, 6, 9]
    with (out / "metrics.jsonl").open("a") as f:
        f.write('{"step": 10, "lo')  # and a torn line
    for change, text in (
        ({"lr": 3e-4}, "lr 0.0001 -> 0.0003"),
        ({"batch_size": 4}, "batch_size 8 -> 4"),
        ({"steps": 24}, "steps 12 -> 24"),
        ({"warmup_steps": 1, "weight_decay": 0.0}, "weight_decay 1e-05 -> 0.0; warmup_steps 2 -> 1"),
        ({"preset": "paper"}, "preset 'cpu' -> 'paper'"),
    ):
        cfg = _cfg(data, out)
        for k, v in change.items():
            setattr(cfg, k, v)
        with pytest.raises(ResumeError, match="other settings") as err:
            train(cfg, resume=True, progress=False)
        assert text in str(err.value)
    assert json.loads((out / "checkpoint" / "state.json").read_text())["config"]["lr"] == 1e-4
    train(_cfg(data, out), resume=True, progress=False)
    assert _rows(out) == _rows(straight)
    _same_weights(straight, out)


def test_overwrite_starts_afresh(data, straight, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(straight, out)
    with pytest.raises(ResumeError, match=r"already holds a checkpoint \(step 12\).*--overwrite"):
        train(_cfg(data, out), progress=False)
    cfg = _cfg(data, out)
    cfg.steps, cfg.checkpoint_every = 6, 6
    train(cfg, progress=False, overwrite=True)
    assert [r["step"] for r in _rows(out)] == [3, 6]
    assert ckpt_io.complete_step(out / "checkpoint") == 6


def test_nothing_to_resume_and_corrupt_checkpoint_files_name_the_file(data, straight, tmp_path):
    with pytest.raises(FileFormatError, match="nothing to resume"):
        train(_cfg(data, tmp_path / "none"), resume=True, progress=False)
    for name, content, message in (
        ("model.safetensors", b"\x00\x01", "model.safetensors is not a readable safetensors file"),
        ("optimizer.pt", b"PK\x03\x04 torn", "optimizer.pt is not a readable optimizer state"),
        ("state.json", b'{"step": 12, "sched', "nothing to resume: only incomplete"),
    ):
        out = tmp_path / name
        shutil.copytree(straight, out)
        (out / "checkpoint" / name).write_bytes(content)
        with pytest.raises(FileFormatError, match=message):
            train(_cfg(data, out), resume=True, progress=False)


def test_validation_episodes_are_checked_like_training_ones(data, tmp_path):
    folder = tmp_path / "eps"
    shutil.copytree(data, folder)
    files = sorted(folder.glob("*.hdf5"))
    from manidp.data.dataset import load_episode, split_episodes

    _, val = split_episodes(files, 0.25, 0)
    ep = load_episode(val[0])
    for label, change, message in (
        ("nan", lambda q: np.where(np.arange(len(q))[:, None] == 3, np.nan, q), "NaN or inf"),
        ("huge", lambda q: q * 1e30, "beyond"),
    ):
        qpos = change(ep.qpos)
        write_episode(val[0], qpos, action=ep.action, extra={"/observations/bme": ep.bme})
        with pytest.raises(FileFormatError, match=f"{val[0].name}.*{message}"):
            train(_cfg(folder, tmp_path / label), progress=False)
    write_episode(val[0], ep.qpos, action=ep.action[:, :7], extra={"/observations/bme": ep.bme})
    with pytest.raises(FileFormatError, match=f"{val[0].name}: /action has 7 values per step, expected 14"):
        train(_cfg(folder, tmp_path / "width"), progress=False)
    bad = ep.bme.copy()
    bad[5] = np.nan
    write_episode(val[0], ep.qpos, action=ep.action, extra={"/observations/bme": bad})
    with pytest.raises(FileFormatError, match=f"{val[0].name}: /observations/bme holds NaN"):
        train(_cfg(folder, tmp_path / "bme"), progress=False)


def test_hidden_temporaries_are_not_episodes(data, tmp_path):
    from manidp.data.dataset import episode_files

    folder = tmp_path / "eps"
    shutil.copytree(data, folder)
    (folder / ".episode_0004.abc.tmp.hdf5").write_bytes(b"\x89HDF torn")
    shutil.copy(folder / "episode_0000.hdf5", folder / ".episode_0005.xyz.tmp.hdf5")
    assert [f.name for f in episode_files(folder)] == [f"episode_{k:04d}.hdf5" for k in range(4)]


def test_non_finite_losses_never_reach_the_jsonl(data, tmp_path, monkeypatch):
    assert ckpt_io.json_number(float("nan")) is None and ckpt_io.json_number(2.5) == 2.5
    from manidp.policies.diffusion import DiffusionPolicy

    original = DiffusionPolicy.compute_loss

    def nan_when_no_grad(self, batch, generator=None):
        loss = original(self, batch, generator)
        return loss * math.nan if not torch.is_grad_enabled() else loss

    monkeypatch.setattr(DiffusionPolicy, "compute_loss", nan_when_no_grad)
    train(_cfg(data, tmp_path / "run"), progress=False)
    text = (tmp_path / "run" / "metrics.jsonl").read_text()
    assert "NaN" not in text and all(r["val_loss"] is None for r in _rows(tmp_path / "run"))
    monkeypatch.setattr(
        DiffusionPolicy, "compute_loss", lambda self, b, g=None: original(self, b, g) * math.inf
    )
    with pytest.raises(InvalidInputError, match="training diverged"):
        train(_cfg(data, tmp_path / "div"), progress=False)


def test_config_values_are_checked_before_anything_runs(data, tmp_path):
    for field, value in (("steps", 0), ("batch_size", -1), ("lr", math.nan), ("checkpoint_every", 0)):
        cfg = TrainConfig(data=data, out=tmp_path / "x", **{field: value})
        with pytest.raises(InvalidInputError, match=field):
            train(cfg, progress=False)
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_sigkilled_training_resumes_to_the_uninterrupted_result(data, tmp_path):
    """`manidp train` in a subprocess, SIGKILLed at whatever moment it has reached after its
    third checkpoint (mid-step, mid-save or mid-row), then resumed: the same weights and rows as
    one uninterrupted run."""
    import os
    import signal
    import subprocess
    import sys
    import time

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.path.join(root, "src")}
    args = ["--data", str(data), "--down-dims", "16,32", "--steps", "40", "--batch-size", "8"]
    args += ["--warmup-steps", "2", "--checkpoint-every", "1", "--log-every", "1", "--seed", "3"]

    def manidp(out, *extra):
        cmd = [sys.executable, "-m", "manidp", "train", *args, "--out", str(out), *extra]
        return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    straight = manidp(tmp_path / "straight")
    assert straight.wait(timeout=600) == 0, straight.stderr.read()[-2000:]
    out = tmp_path / "killed"
    proc = manidp(out)
    deadline = time.time() + 300
    while time.time() < deadline and (ckpt_io.find_checkpoint(out / "checkpoint") or (None, 0))[1] < 3:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "policy").exists()  # killed before the end
    resumed = manidp(out, "--resume")
    assert resumed.wait(timeout=600) == 0, resumed.stderr.read()[-2000:]
    _same_weights(tmp_path / "straight", out)
    assert _rows(out) == _rows(tmp_path / "straight")
    assert [r["step"] for r in _rows(out)] == list(range(1, 41))
