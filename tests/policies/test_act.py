"""ACT: CVAE loss, KL identities, temporal ensembling, persistence, training through manidp.train."""

import functools
import json
import math

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from manidp.data import synthetic_joint_trajectory, write_episode
from manidp.data.dataset import EpisodeWindows, load_episode
from manidp.errors import FileFormatError, ResumeError, ShapeError
from manidp.policies import POLICIES, load_policy, policy_classes
from manidp.policies.act import ACTConfig, ACTPolicy, TemporalEnsembler, kl_divergence
from manidp.policies.diffusion import DiffusionConfig, DiffusionPolicy
from manidp.robot import DualArm
from manidp.train import TrainConfig, train
from manidp.train import trainer as trainer_module

OBS = {"qpos": 14, "bme_log": 6, "object_state": 0}
TINY = dict(
    dim_model=32,
    n_heads=4,
    dim_feedforward=64,
    n_encoder_layers=1,
    n_vae_encoder_layers=1,
    latent_dim=8,
    chunk_size=8,
    n_action_steps=4,
)


@pytest.fixture(autouse=True)
def one_thread():
    """These networks are tiny: a second intra-op thread only adds synchronisation (30x the CPU
    time per step measured on a loaded 2-core machine)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def episode_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("act_eps")
    arm = DualArm.aloha()
    for k in range(4):
        q = synthetic_joint_trajectory(arm.home.numpy(), steps=20, seed=k)
        write_episode(
            root / f"episode_{k:04d}.hdf5",
            q,
            extra={"/observations/bme": arm.bam(torch.from_numpy(q)).numpy()},
        )
    return root


@pytest.fixture(scope="module")
def dataset(episode_dir):
    eps = [load_episode(p) for p in sorted(episode_dir.glob("*.hdf5"))[:2]]
    return EpisodeWindows(eps, **ACTConfig(obs_dims=OBS, **TINY).window_kwargs())


def _policy(dataset, **kw) -> ACTPolicy:
    torch.manual_seed(0)
    return ACTPolicy(ACTConfig(**{"obs_dims": OBS, **TINY, **kw}), ACTPolicy.fit_normalizers(dataset))


def _batch(dataset, n=16):
    items = [dataset[i] for i in range(0, len(dataset), max(1, len(dataset) // n))][:n]
    return {k: torch.stack([it[k] for it in items]) for k in items[0]}


def _obs(batch):
    return {k: v for k, v in batch.items() if k.startswith("obs/")}


def test_presets_and_windows():
    paper = ACTConfig.preset("paper")
    assert (paper.dim_model, paper.n_heads, paper.dim_feedforward) == (512, 8, 3200)
    assert (paper.n_encoder_layers, paper.n_decoder_layers, paper.latent_dim) == (4, 1, 32)
    assert (paper.kl_weight, paper.dropout, paper.optimizer_lr, paper.optimizer_weight_decay) == (
        10.0,
        0.1,
        1e-5,
        1e-4,
    )
    assert paper.chunk_size == 20 and paper.temporal_ensemble  # 2 s at 10 Hz
    assert paper.training_preset() == {"lr": 1e-5, "weight_decay": 1e-4, "schedule": "constant"}
    assert ACTConfig(use_policy_training_preset=False).training_preset() == {}
    # every step of an episode starts a training chunk (chunks past the end repeat the last action)
    assert ACTConfig().window_kwargs() == {"horizon": 20, "n_obs_steps": 1, "n_action_steps": 20}
    assert policy_classes("act") == (ACTConfig, ACTPolicy) and set(POLICIES) == {"dp", "act"}
    with pytest.raises(ValueError, match="policy must be one of"):
        policy_classes("bc")
    with pytest.raises(ValueError, match="preset must be one of"):
        ACTConfig.preset("huge")
    with pytest.raises(ValueError, match="n_action_steps"):
        ACTConfig(chunk_size=4, n_action_steps=5)


def test_dataset_windows_cover_every_step(dataset):
    assert len(dataset) == 2 * 20  # one window per step of each 20-step episode
    item = dataset[19]  # the last step of the first episode: its chunk repeats the last action
    assert item["obs/qpos"].shape == (1, 14) and item["action"].shape == (8, 14)
    assert torch.equal(item["action"][0], item["action"][-1])


def test_kl_divergence_identities():
    mu, logvar = torch.zeros(5, 32), torch.zeros(5, 32)
    assert torch.equal(kl_divergence(mu, logvar), torch.zeros(5))  # the posterior is the prior
    gen = torch.Generator().manual_seed(0)
    mu, logvar = torch.randn(4, 3, generator=gen), torch.randn(4, 3, generator=gen)
    post = torch.distributions.Normal(mu, (0.5 * logvar).exp())
    prior = torch.distributions.Normal(torch.zeros(3), torch.ones(3))
    expected = torch.distributions.kl_divergence(post, prior).sum(-1)
    torch.testing.assert_close(kl_divergence(mu, logvar), expected)
    assert float(kl_divergence(torch.ones(1, 1), torch.zeros(1, 1))) == pytest.approx(0.5)


def test_kl_term_is_zero_when_the_encoder_outputs_the_standard_normal(dataset):
    policy = _policy(dataset)
    batch = _batch(dataset)
    with torch.no_grad():
        assert float(policy.loss_terms(batch, torch.Generator().manual_seed(0))["kl"]) > 0.0
        policy.model.vae_latent_proj.weight.zero_()  # mu = 0 and log variance = 0 for every input
        policy.model.vae_latent_proj.bias.zero_()
        terms = policy.loss_terms(batch, torch.Generator().manual_seed(0))
    assert float(terms["kl"]) == 0.0
    assert torch.equal(terms["loss"], terms["l1"])


def test_loss_falls_when_overfitting_one_batch(dataset):
    policy = _policy(dataset, dropout=0.0)
    batch = _batch(dataset)
    opt = torch.optim.AdamW(policy.model.parameters(), lr=2e-3)
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        first = policy.loss_terms(batch, torch.Generator().manual_seed(1))
    for _ in range(80):
        opt.zero_grad()
        policy.compute_loss(batch, gen).backward()
        opt.step()
    with torch.no_grad():
        last = policy.loss_terms(batch, torch.Generator().manual_seed(1))
    assert float(last["loss"]) < 0.3 * float(first["loss"])
    assert float(last["l1"]) < 0.5 * float(first["l1"])
    # the posterior-free prediction (z = 0) fits the batch too
    pred = policy.normalizers["action"].normalize(policy.predict_action_chunk(_obs(batch)))
    target = policy.normalizers["action"].normalize(batch["action"])
    assert float((pred - target).abs().mean()) < 0.5 * float(first["l1"])


def test_loss_is_reproducible_with_the_generator(dataset):
    policy = _policy(dataset)  # dropout 0.1, in training mode
    batch = _batch(dataset)
    a = policy.compute_loss(batch, torch.Generator().manual_seed(5))
    torch.manual_seed(123)  # the global RNG does not matter
    b = policy.compute_loss(batch, torch.Generator().manual_seed(5))
    c = policy.compute_loss(batch, torch.Generator().manual_seed(6))
    assert torch.equal(a, b) and not torch.equal(a, c)
    with pytest.raises(ShapeError, match="obs/qpos must be"):
        policy.compute_loss({**batch, "obs/qpos": batch["obs/qpos"].repeat(1, 2, 1)})


def test_inference_uses_z_zero_and_is_deterministic(dataset):
    policy = _policy(dataset)
    obs = _obs(_batch(dataset, 3))
    a, b = policy.predict_action_chunk(obs), policy.predict_action_chunk(obs)
    assert a.shape == (3, 8, 14) and torch.equal(a, b) and policy.model.training  # mode restored
    policy.model.eval()
    with torch.no_grad():
        state = policy._state(obs)
        z_zero = policy.model(state)[0]
        latent = policy.model.latent_proj
        latent.bias.add_(1.0)  # z enters only through its projection: a shift shows z is zero
        shifted = policy.model(state)[0]
    torch.testing.assert_close(policy.normalizers["action"].unnormalize(z_zero), b)
    assert not torch.allclose(shifted, z_zero)


def test_temporal_ensembling_equals_a_hand_computation():
    c0 = np.array([[1.0], [2.0], [3.0]])  # chunks of 3 steps, predicted at steps 0, 1, 2, 3
    c1 = np.array([[10.0], [20.0], [30.0]])
    c2 = np.array([[100.0], [200.0], [300.0]])
    c3 = np.array([[1000.0], [2000.0], [3000.0]])
    w0, w1, w2 = 1.0, math.exp(-0.01), math.exp(-0.02)  # i = 0 the oldest prediction
    ens = TemporalEnsembler(3, 0.01)
    assert ens.update(c0)[0] == pytest.approx(1.0)
    assert ens.update(c1)[0] == pytest.approx((w0 * 2.0 + w1 * 10.0) / (w0 + w1))
    assert ens.update(c2)[0] == pytest.approx((w0 * 3.0 + w1 * 20.0 + w2 * 100.0) / (w0 + w1 + w2))
    # c0 has no action for step 3: the oldest prediction is now c1's
    assert ens.update(c3)[0] == pytest.approx((w0 * 30.0 + w1 * 200.0 + w2 * 1000.0) / (w0 + w1 + w2))
    ens.reset()
    assert ens.update(c3)[0] == pytest.approx(1000.0)


def _scripted(policy, chunks):
    calls = []

    def predict(obs, generator=None, episode_step=None):
        calls.append(episode_step)
        return torch.as_tensor(chunks[len(calls) - 1], dtype=torch.float32)[None]

    policy.predict_action_chunk = predict
    return calls


def _env_obs(dataset, i=0):
    ep = dataset.episodes[0]
    return {"qpos": ep.qpos[i], "bme": ep.bme[i], "object_state": ep.object_state[i]}


def test_select_action_ensembles_every_step_or_executes_n_action_steps(dataset):
    policy = _policy(dataset, chunk_size=3, n_action_steps=2)
    chunks = [np.full((3, 14), 10.0**k) * np.arange(1, 4)[:, None] for k in range(4)]
    calls = _scripted(policy, chunks)
    obs = _env_obs(dataset)
    acts = [policy.select_action(obs)[0] for _ in range(3)]
    w = np.exp(-0.01 * np.arange(3))
    assert calls == [0, 1, 2]  # a chunk at every step
    assert acts[2] == pytest.approx((w[0] * 3 + w[1] * 20 + w[2] * 100) / w.sum())
    off = _policy(dataset, chunk_size=3, n_action_steps=2, temporal_ensemble=False)
    calls = _scripted(off, chunks)
    acts = [off.select_action(obs)[0] for _ in range(4)]
    assert calls == [0, 2] and acts == pytest.approx([1.0, 2.0, 10.0, 20.0])
    off.reset()
    off.select_action(obs)
    assert calls == [0, 2, 0]


def test_save_and_load_round_trip_gives_the_same_actions(dataset, tmp_path):
    policy = _policy(dataset)
    folder = policy.save_pretrained(tmp_path / "act")
    loaded = load_policy(folder)
    assert isinstance(loaded, ACTPolicy) and loaded.name == "act" and loaded.config == policy.config
    obs = _obs(_batch(dataset, 4))
    assert torch.equal(policy.predict_action_chunk(obs), loaded.predict_action_chunk(obs))
    env_obs = _env_obs(dataset, 5)
    for _ in range(3):
        np.testing.assert_array_equal(policy.select_action(env_obs), loaded.select_action(env_obs))
    assert load_policy(folder, guidance="off").config == policy.config
    with pytest.raises(ValueError, match="ACT folder"):
        load_policy(folder, guidance="on")


def test_checkpoints_of_another_config_or_type_are_refused(dataset, tmp_path):
    folder = _policy(dataset).save_pretrained(tmp_path / "act")
    wider = _policy(dataset, dim_model=48).save_pretrained(tmp_path / "wider")
    (folder / "model.safetensors").write_bytes((wider / "model.safetensors").read_bytes())
    with pytest.raises(FileFormatError, match="written with another config"):
        ACTPolicy.from_pretrained(folder)
    with pytest.raises(FileFormatError, match="written with another config"):
        load_policy(folder)
    dp = DiffusionPolicy(
        DiffusionConfig(down_dims=(16, 32), step_embed_dim=16, obs_dims=OBS),
        DiffusionPolicy.fit_normalizers(dataset),
    ).save_pretrained(tmp_path / "dp")
    with pytest.raises(FileFormatError, match=r"expected 'manidp\.act'"):
        ACTPolicy.from_pretrained(dp)
    with pytest.raises(FileFormatError, match=r"expected 'manidp\.diffusion'"):
        DiffusionPolicy.from_pretrained(wider)
    meta = json.loads((wider / "config.json").read_text())
    meta["config"]["down_dims"] = [16, 32]
    (wider / "config.json").write_text(json.dumps(meta))
    with pytest.raises(FileFormatError, match="not an ACT config"):
        ACTPolicy.from_pretrained(wider)


def _train_cfg(data, out, **kw):
    return TrainConfig(
        data=data,
        out=out,
        policy="act",
        steps=8,
        batch_size=8,
        checkpoint_every=4,
        log_every=4,
        val_fraction=0.25,
        policy_overrides=TINY,
        **kw,
    )


def test_training_through_the_shared_loop_and_resume(episode_dir, tmp_path, monkeypatch):
    policy = train(_train_cfg(episode_dir, tmp_path / "straight"), progress=False)
    ckpt = tmp_path / "straight" / "checkpoint"
    assert isinstance(policy, ACTPolicy) and not (ckpt / "ema.safetensors").exists()  # no EMA for ACT
    rows = [json.loads(r) for r in (tmp_path / "straight" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [4, 8] and all(math.isfinite(r["val_loss"]) for r in rows)
    assert all(r["lr"] == 1e-5 for r in rows)  # ACT's own preset: constant 1e-5, not the loop's 1e-4
    loaded = load_policy(tmp_path / "straight" / "policy")
    for (k, a), b in zip(policy.model.state_dict().items(), loaded.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), k

    original = trainer_module._step_generator

    def interrupt(seed, step, rank=0):
        if step == 6:  # after the checkpoint of step 4
            raise KeyboardInterrupt
        return original(seed, step, rank)

    monkeypatch.setattr(trainer_module, "_step_generator", interrupt)
    with pytest.raises(KeyboardInterrupt):
        train(_train_cfg(episode_dir, tmp_path / "resumed"), progress=False)
    monkeypatch.setattr(trainer_module, "_step_generator", original)
    torch.manual_seed(99)  # the global RNG state differs from the uninterrupted run's
    train(_train_cfg(episode_dir, tmp_path / "resumed"), resume=True, progress=False)
    a = load_file(str(ckpt / "model.safetensors"))
    b = load_file(str(tmp_path / "resumed" / "checkpoint" / "model.safetensors"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    other = _train_cfg(episode_dir, tmp_path / "resumed")
    other.policy, other.policy_overrides = "dp", {}
    with pytest.raises(ResumeError, match="written for policy 'act'"):
        train(other, resume=True, progress=False)


def test_ema_is_a_switch_and_the_preset_can_be_turned_off(episode_dir, tmp_path):
    overrides = {**TINY, "use_policy_training_preset": False}
    cfg = _train_cfg(episode_dir, tmp_path / "ema", ema=True, lr=3e-4, warmup_steps=0)
    cfg.policy_overrides = overrides
    train(cfg, progress=False)
    assert (tmp_path / "ema" / "checkpoint" / "ema.safetensors").exists()
    rows = [json.loads(r) for r in (tmp_path / "ema" / "metrics.jsonl").read_text().splitlines()]
    assert rows[0]["lr"] == pytest.approx(3e-4 * 0.5 * (1 + math.cos(math.pi * 4 / 8)))  # the loop's cosine
    with pytest.raises(ResumeError, match="ema True -> False"):
        cfg.ema = False
        train(cfg, resume=True, progress=False)


def test_evaluation_runs_an_act_folder(dataset, tmp_path):
    from manidp.eval.policy_eval import EvalConfig, evaluate_policy
    from tests.eval.test_policy_eval import TASK, register_task

    register_task()
    policy = ACTPolicy(
        ACTConfig(**{**TINY, "obs_dims": {"qpos": 14, "bme_log": 6, "object_state": 3}}),
        {**ACTPolicy.fit_normalizers(dataset), "object_state": _unit_normalizer(3)},
    )
    folder = policy.save_pretrained(tmp_path / "act")
    cfg = EvalConfig(task=TASK, episodes=1, out=tmp_path / "eval")
    summary = evaluate_policy(functools.partial(load_policy, folder), cfg, progress=False)
    assert summary["policy"] == "act" and summary["episodes"] == 1 and summary["msr"] in (0.0, 1.0)


def _unit_normalizer(dim):
    from manidp.data.normalizer import MinMaxNormalizer

    return MinMaxNormalizer(-np.ones(dim), np.ones(dim))
