"""Training the diffusion policy: AdamW, cosine LR with warm-up, EMA of the weights, validation loss,
atomic periodic checkpoints, resume, a progress bar and metrics.jsonl; one process or several (DDP
through `accelerate launch`, e.g. `accelerate launch --multi_gpu --num_processes 2 -m manidp train ...`,
which runs over gloo on a CPU machine).

Every random choice of step k (the batch's windows, the noise and the diffusion timesteps) comes
from generators seeded with (seed, k) (and the rank, under DDP), so an interrupted run resumed from
a checkpoint takes the same steps as an uninterrupted one and ends with the same weights. Under DDP
each of the P processes draws batch_size / P windows and the gradients are averaged, so every rank
holds the same weights; OUT/ddp.json records a checksum of each rank's weights at the end.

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
from accelerate import Accelerator
from diffusers.optimization import get_cosine_schedule_with_warmup
from diffusers.training_utils import EMAModel
from safetensors.torch import load_file, save_file
from tqdm.auto import tqdm

from manidp.data.dataset import EpisodeWindows, episode_files, load_episode, split_episodes
from manidp.errors import FileFormatError
from manidp.policies.diffusion import DiffusionConfig, DiffusionPolicy
from manidp.utils.io import write_json_atomic


@dataclass
class TrainConfig:
    data: Path
    out: Path
    preset: str = "cpu"
    steps: int = 2000
    batch_size: int = 128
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


def _step_generator(seed: int, step: int, rank: int = 0) -> torch.Generator:
    entropy = [seed, step] if rank == 0 else [seed, step, rank]
    return torch.Generator().manual_seed(int(np.random.SeedSequence(entropy).generate_state(1)[0]))


def _weights_checksum(model: torch.nn.Module) -> torch.Tensor:
    """A position-weighted sum of all weights (float64): equal on two ranks only if the weights are."""
    total = torch.zeros((), dtype=torch.float64)
    for p in model.parameters():
        flat = p.detach().double().flatten().cpu()
        total += (flat * torch.linspace(1.0, 2.0, flat.numel(), dtype=torch.float64)).sum()
    return total


def _save_checkpoint(
    folder: Path,
    net: torch.nn.Module,
    policy: DiffusionPolicy,
    ema: EMAModel,
    optimizer,
    scheduler,
    step: int,
    cfg: TrainConfig,
) -> None:
    """Write into a temporary folder, then swap it in: a crash never leaves a half checkpoint.
    `net` is the plain (not DDP-wrapped) UNet."""
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_file(
        {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()},
        str(tmp / "model.safetensors"),
    )
    save_file(
        {f"p{i}": p.detach().cpu().contiguous() for i, p in enumerate(ema.shadow_params)},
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
    load = lambda files: [  # noqa: E731
        load_episode(f, robot=cfg.robot, kind=cfg.kind, cameras=policy_cfg.cameras) for f in files
    ]
    kw = dict(
        horizon=policy_cfg.horizon,
        n_obs_steps=policy_cfg.n_obs_steps,
        n_action_steps=policy_cfg.n_action_steps,
    )
    return EpisodeWindows(load(train_files), **kw), (
        EpisodeWindows(load(val_files), **kw) if val_files else None
    )


def make_accelerator() -> Accelerator:
    """The process's Accelerator; on a machine without CUDA it must be told to use the CPU, or a
    multi-process launch is not recognised as distributed (it then runs over gloo)."""
    return Accelerator(cpu=not torch.cuda.is_available())


def train(
    cfg: TrainConfig, resume: bool = False, progress: bool = True, accelerator: Accelerator | None = None
) -> DiffusionPolicy:
    """Train (or resume) and return the EMA policy, also saved in OUT/policy (by the main process)."""
    accelerator = accelerator or make_accelerator()
    rank, world, main = accelerator.process_index, accelerator.num_processes, accelerator.is_main_process
    if cfg.batch_size % world:
        raise ValueError(f"batch_size {cfg.batch_size} must be divisible by the {world} processes")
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
    optimizer = torch.optim.AdamW(
        policy.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True
    )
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
    net = policy.model.to(accelerator.device)
    ema.to(accelerator.device)
    # the LR scheduler stays unwrapped: one step per optimisation step whatever the process count
    policy.model, optimizer = accelerator.prepare(net, optimizer)
    device = accelerator.device
    if main:
        out.mkdir(parents=True, exist_ok=True)
    metrics = (out / "metrics.jsonl").open("a") if main else None
    bar = tqdm(
        range(start, cfg.steps), initial=start, total=cfg.steps, desc="train", disable=not (progress and main)
    )
    to_device = lambda b: {k: v.to(device) for k, v in b.items()}  # noqa: E731
    try:
        for step in bar:
            gen = _step_generator(cfg.seed, step, rank)
            batch = to_device(_batch(train_set, cfg.batch_size // world, gen))
            loss = policy.compute_loss(batch, gen)
            optimizer.zero_grad()
            accelerator.backward(loss)
            optimizer.step()
            scheduler.step()
            ema.step(net.parameters())
            bar.set_postfix(loss=f"{loss.item():.4f}")
            done = step + 1
            if done % cfg.log_every == 0 or done == cfg.steps:
                row = {"step": done, "loss": loss.item(), "lr": scheduler.get_last_lr()[0]}
                if val_set is not None:
                    with torch.no_grad():
                        vgen = _step_generator(cfg.seed + 1, 0)
                        row["val_loss"] = policy.compute_loss(
                            to_device(_batch(val_set, cfg.batch_size, vgen)), vgen
                        ).item()
                if metrics is not None:
                    metrics.write(json.dumps(row) + "\n")
                    metrics.flush()
            if done % cfg.checkpoint_every == 0 or done == cfg.steps:
                if main:
                    _save_checkpoint(ckpt, net, policy, ema, optimizer, scheduler, done, cfg)
                accelerator.wait_for_everyone()
    finally:
        if metrics is not None:
            metrics.close()
        bar.close()
    policy.model = net
    if world > 1:
        sums = accelerator.gather(_weights_checksum(net).reshape(1).to(device)).cpu().tolist()
        if main:
            write_json_atomic(
                out / "ddp.json",
                {"world_size": world, "weights_checksum_per_rank": sums, "identical": len(set(sums)) == 1},
            )
    ema.copy_to(net.parameters())
    policy.to("cpu")
    if main:
        policy.save_pretrained(out / "policy")
    accelerator.wait_for_everyone()
    return policy
