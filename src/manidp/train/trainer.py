"""Training the diffusion policy: AdamW, cosine LR with warm-up, EMA of the weights, validation loss,
atomic periodic checkpoints, resume, a progress bar and metrics.jsonl.

Every random choice of step k (the batch's windows, the noise and the diffusion timesteps) comes
from generators seeded with (seed, k), so an interrupted run resumed from a checkpoint takes the same
steps as an uninterrupted one and ends with the same weights.

    OUT/checkpoint/   model.safetensors, ema.safetensors, optimizer.pt (tensors only, loaded with
                      weights_only=True), state.json (step, LR schedule, config)
    OUT/policy/       the EMA policy (DiffusionPolicy.save_pretrained), written at the end
    OUT/metrics.jsonl one JSON object per logged step
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from diffusers.optimization import get_cosine_schedule_with_warmup
from diffusers.training_utils import EMAModel
from safetensors.torch import load_file, save_file
from tqdm.auto import tqdm

from manidp.data.dataset import EpisodeWindows, episode_files, load_episode, split_episodes
from manidp.errors import FileFormatError
from manidp.policies.diffusion import DiffusionConfig, DiffusionPolicy


@dataclass
class TrainConfig:
    data: Path
    out: Path
    preset: str = "cpu"
    steps: int = 2000
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 1e-5
    warmup_steps: int = 500
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    val_fraction: float = 0.1
    checkpoint_every: int = 500
    log_every: int = 50
    seed: int = 0
    robot: str | None = None  # to compute BMEs for files that lack them
    kind: str = "bam"
    policy_overrides: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["data"], d["out"] = str(self.data), str(self.out)
        return d


def _batch(dataset: EpisodeWindows, size: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
    idx = torch.randint(0, len(dataset), (size,), generator=generator).tolist()
    items = [dataset[i] for i in idx]
    return {k: torch.stack([it[k] for it in items]) for k in items[0]}


def _step_generator(seed: int, step: int) -> torch.Generator:
    return torch.Generator().manual_seed(int(np.random.SeedSequence([seed, step]).generate_state(1)[0]))


def _save_checkpoint(
    folder: Path, policy: DiffusionPolicy, ema: EMAModel, optimizer, scheduler, step: int, cfg: TrainConfig
) -> None:
    """Write into a temporary folder, then swap it in: a crash never leaves a half checkpoint."""
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_file(
        {k: v.detach().contiguous() for k, v in policy.model.state_dict().items()},
        str(tmp / "model.safetensors"),
    )
    save_file(
        {f"p{i}": p.detach().contiguous() for i, p in enumerate(ema.shadow_params)},
        str(tmp / "ema.safetensors"),
    )
    torch.save(optimizer.state_dict(), tmp / "optimizer.pt")
    state = {
        "step": step,
        "scheduler": scheduler.state_dict(),
        "ema_optimization_step": int(ema.optimization_step),
        "config": cfg.to_dict(),
        "policy_config": policy.config.to_dict(),
        "normalizers": {k: n.to_dict() for k, n in policy.normalizers.items()},
    }
    (tmp / "state.json").write_text(json.dumps(state))
    old = folder.with_name(folder.name + ".old")
    if folder.exists():
        os.replace(folder, old)
    os.replace(tmp, folder)
    shutil.rmtree(old, ignore_errors=True)


def _datasets(cfg: TrainConfig, policy_cfg: DiffusionConfig) -> tuple[EpisodeWindows, EpisodeWindows | None]:
    train_files, val_files = split_episodes(episode_files(cfg.data), cfg.val_fraction, cfg.seed)
    load = lambda files: [load_episode(f, robot=cfg.robot, kind=cfg.kind) for f in files]  # noqa: E731
    kw = dict(
        horizon=policy_cfg.horizon,
        n_obs_steps=policy_cfg.n_obs_steps,
        n_action_steps=policy_cfg.n_action_steps,
    )
    return EpisodeWindows(load(train_files), **kw), (
        EpisodeWindows(load(val_files), **kw) if val_files else None
    )


def train(cfg: TrainConfig, resume: bool = False, progress: bool = True) -> DiffusionPolicy:
    """Train (or resume) and return the EMA policy, also saved in OUT/policy."""
    out = Path(cfg.out)
    ckpt = out / "checkpoint"
    state = None
    if resume:
        if not (ckpt / "state.json").exists():
            raise FileFormatError(f"nothing to resume: no checkpoint in {ckpt}")
        state = json.loads((ckpt / "state.json").read_text())
        if state["config"]["data"] != str(cfg.data) or state["config"]["seed"] != cfg.seed:
            raise FileFormatError(
                f"{ckpt} was written for data {state['config']['data']!r} / seed "
                f"{state['config']['seed']}, not {str(cfg.data)!r} / {cfg.seed}"
            )
    torch.manual_seed(cfg.seed)
    probe = DiffusionConfig.preset(cfg.preset, **cfg.policy_overrides)
    train_set, val_set = _datasets(cfg, probe)
    obs_dims = {k: int(train_set.features[0][k].shape[-1]) for k in ("qpos", "bme_log", "object_state")}
    policy_cfg = DiffusionConfig.preset(cfg.preset, **{"obs_dims": obs_dims, **cfg.policy_overrides})
    if state is not None and DiffusionConfig.from_dict(state["policy_config"]) != policy_cfg:
        raise FileFormatError(
            f"{ckpt} was written with another policy config; start a new run or pass the same one"
        )
    policy = DiffusionPolicy(policy_cfg, DiffusionPolicy.fit_normalizers(train_set))
    optimizer = torch.optim.AdamW(policy.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = get_cosine_schedule_with_warmup(optimizer, min(cfg.warmup_steps, cfg.steps // 10), cfg.steps)
    ema = EMAModel(
        policy.model.parameters(), power=cfg.ema_power, decay=cfg.ema_max_decay, use_ema_warmup=True
    )
    start = 0
    if state is not None:
        policy.model.load_state_dict(load_file(str(ckpt / "model.safetensors")))
        shadow = load_file(str(ckpt / "ema.safetensors"))
        ema.shadow_params = [shadow[f"p{i}"].clone() for i in range(len(shadow))]
        ema.optimization_step = state["ema_optimization_step"]
        optimizer.load_state_dict(torch.load(ckpt / "optimizer.pt", weights_only=True))
        scheduler.load_state_dict(state["scheduler"])
        start = int(state["step"])
    out.mkdir(parents=True, exist_ok=True)
    metrics = (out / "metrics.jsonl").open("a")
    bar = tqdm(range(start, cfg.steps), initial=start, total=cfg.steps, desc="train", disable=not progress)
    try:
        for step in bar:
            gen = _step_generator(cfg.seed, step)
            batch = _batch(train_set, cfg.batch_size, gen)
            loss = policy.compute_loss(batch, gen)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            scheduler.step()
            ema.step(policy.model.parameters())
            bar.set_postfix(loss=f"{loss.item():.4f}")
            done = step + 1
            if done % cfg.log_every == 0 or done == cfg.steps:
                row = {"step": done, "loss": loss.item(), "lr": scheduler.get_last_lr()[0]}
                if val_set is not None:
                    with torch.no_grad():
                        vgen = _step_generator(cfg.seed + 1, 0)
                        row["val_loss"] = policy.compute_loss(
                            _batch(val_set, cfg.batch_size, vgen), vgen
                        ).item()
                metrics.write(json.dumps(row) + "\n")
                metrics.flush()
            if done % cfg.checkpoint_every == 0 or done == cfg.steps:
                _save_checkpoint(ckpt, policy, ema, optimizer, scheduler, done, cfg)
    finally:
        metrics.close()
        bar.close()
    ema.copy_to(policy.model.parameters())
    policy.save_pretrained(out / "policy")
    return policy
