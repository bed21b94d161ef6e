"""Training any policy of `manidp.policies.POLICIES` (the diffusion policy by default, ACT): AdamW,
cosine LR with warm-up (or the policy's own optimiser preset), EMA of the weights (where the policy's
users expect one: DP yes, ACT no; `TrainConfig.ema` switches it), validation loss, atomic periodic
checkpoints, resume, a progress bar and metrics.jsonl; one process or several (DDP
through `accelerate launch`, e.g. `accelerate launch --multi_gpu --num_processes 2 -m manidp train ...`,
which runs over gloo on a CPU machine).

Every random choice of step k (the batch's windows, the noise and the diffusion timesteps) comes
from generators seeded with (seed, k) (and the rank, under DDP), so an interrupted run resumed from
a checkpoint takes the same steps as an uninterrupted one and ends with the same weights. Under DDP
each of the P processes draws batch_size / P windows and the gradients are averaged, so every rank
holds the same weights; OUT/ddp.json records a checksum of each rank's weights at the end.

    OUT/checkpoint/   model.safetensors, ema.safetensors (with EMA), optimizer.pt (tensors only, loaded with
                      weights_only=True), state.json (step, LR schedule, config); saving and crash
                      recovery in `manidp.train.checkpoint`
    OUT/policy/       the (EMA) policy (save_pretrained), written at the end
    OUT/metrics.jsonl one JSON object per logged step (a non-finite validation loss is null)

A resume continues from the checkpoint with the same settings (others are refused) and cuts
metrics.jsonl back to the rows of the checkpoint's step and before, so no row is duplicated. A
new run into a folder that holds a checkpoint is refused unless `overwrite` is set.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from accelerate import Accelerator
from diffusers.optimization import get_scheduler
from diffusers.training_utils import EMAModel
from tqdm.auto import tqdm

from manidp.data.dataset import (
    Episode,
    EpisodeWindows,
    check_widths,
    episode_files,
    load_episode,
    split_episodes,
)
from manidp.data.formats import FORMATS, detect_format, hdf5_at_policy_rate, load_training_episodes
from manidp.errors import FileFormatError, InvalidInputError, ResumeError
from manidp.policies.registry import policy_classes
from manidp.train import checkpoint as ckpt_io
from manidp.train.tracking import Tracker, check_tracker
from manidp.utils.io import prepare_output_dir, write_json_atomic


@dataclass
class TrainConfig:
    data: Path
    out: Path
    policy: str = "dp"  # a name in manidp.policies.POLICIES: "dp" or "act"
    preset: str = "cpu"
    steps: int = 2000
    batch_size: int = 128
    lr: float = 1e-4
    weight_decay: float = 1e-5
    warmup_steps: int = 500
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    ema: bool | None = None  # None: as the policy's users expect (DP on, ACT off)
    val_fraction: float = 0.1
    checkpoint_every: int = 500
    log_every: int = 50
    seed: int = 0
    robot: str | None = None  # to compute BMEs for files that lack them
    kind: str = "bam"
    policy_overrides: dict[str, Any] = field(default_factory=dict)
    data_format: str | None = None  # "hdf5" or "lerobot"; None: detected (manidp.data.formats)
    log: str | None = None  # also log to "tensorboard" or "wandb" (offline), beside metrics.jsonl

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["data"], d["out"] = str(self.data), str(self.out)
        return d

    def check(self) -> None:
        """InvalidInputError for a setting no run can use."""
        for name in ("steps", "batch_size", "checkpoint_every", "log_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise InvalidInputError(f"{name} must be a positive integer, got {value!r}")
        if not isinstance(self.warmup_steps, int) or self.warmup_steps < 0:
            raise InvalidInputError(f"warmup_steps must be an integer >= 0, got {self.warmup_steps!r}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise InvalidInputError(f"lr must be a finite number > 0, got {self.lr!r}")
        for name in ("weight_decay", "ema_power"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise InvalidInputError(f"{name} must be a finite number >= 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.ema_max_decay <= 1.0:
            raise InvalidInputError(f"ema_max_decay must lie in [0, 1], got {self.ema_max_decay!r}")
        policy_classes(self.policy)  # a known policy name
        if self.kind not in ("bam", "brm"):
            raise InvalidInputError(f"kind must be 'bam' or 'brm', got {self.kind!r}")
        if self.data_format not in (None, *FORMATS):
            raise InvalidInputError(
                f"data_format must be one of {list(FORMATS)} or None, got {self.data_format!r}"
            )
        check_tracker(self.log)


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
    policy: torch.nn.Module,
    ema: EMAModel | None,
    optimizer,
    scheduler,
    step: int,
    cfg: TrainConfig,
) -> None:
    """Atomic checkpoint of the run (see `manidp.train.checkpoint`); `net` is the plain (not
    DDP-wrapped) UNet."""
    state = {
        "step": step,
        "scheduler": scheduler.state_dict(),
        "ema_optimization_step": int(ema.optimization_step) if ema is not None else None,
        "config": cfg.to_dict(),
        "policy_config": policy.config.to_dict(),
        "normalizers": {k: n.to_dict() for k, n in policy.normalizers.items()},
    }
    ckpt_io.save_checkpoint(
        folder,
        net.state_dict(),
        None if ema is None else {f"p{i}": p for i, p in enumerate(ema.shadow_params)},
        optimizer.state_dict(),
        state,
    )


def _load_checkpoint(
    folder: Path, state: dict[str, Any], policy: torch.nn.Module, ema: EMAModel | None, optimizer, scheduler
) -> int:
    """Restore the run's weights, EMA, optimizer and schedule from a checkpoint; its step.
    Unreadable or mismatched files raise FileFormatError naming them."""
    weights = ckpt_io.load_tensors(folder / "model.safetensors")
    try:
        policy.model.load_state_dict(weights)
    except RuntimeError as err:
        raise FileFormatError(f"{folder / 'model.safetensors'} does not fit the policy ({err})") from err
    if (ema is not None) != (folder / "ema.safetensors").exists():
        raise ResumeError(
            f"{folder} was written with EMA {'off' if ema is not None else 'on'}; pass the same ema"
        )
    if ema is not None:
        _load_ema(folder, state, policy, ema)
    optimizer_state = ckpt_io.load_optimizer_state(folder / "optimizer.pt")
    try:
        optimizer.load_state_dict(optimizer_state)
        scheduler.load_state_dict(state["scheduler"])
    except (ValueError, KeyError, TypeError) as err:
        raise FileFormatError(
            f"{folder}: the optimizer or LR-schedule state does not fit this run ({err})"
        ) from err
    return int(state["step"])


def _load_ema(folder: Path, state: dict[str, Any], policy: torch.nn.Module, ema: EMAModel) -> None:
    shadow = ckpt_io.load_tensors(folder / "ema.safetensors")
    params = list(policy.model.parameters())
    keys = [f"p{i}" for i in range(len(params))]
    if sorted(shadow) != sorted(keys) or any(
        shadow[k].shape != p.shape for k, p in zip(keys, params, strict=True)
    ):
        raise FileFormatError(
            f"{folder / 'ema.safetensors'} does not hold the policy's {len(params)} EMA tensors"
        )
    ema.shadow_params = [shadow[k].clone() for k in keys]
    ema.optimization_step = int(state["ema_optimization_step"])


def _prepare_out(cfg: TrainConfig, resume: bool, overwrite: bool, main: bool) -> dict[str, Any] | None:
    """Check OUT for this run and bring it into shape; the checkpoint state to resume from, or None.

    resume: recover OUT/checkpoint (from .tmp / .old after a crash), refuse other settings, cut
    metrics.jsonl back to its step. Otherwise: refuse a folder with a checkpoint unless
    `overwrite` (which removes it and the metrics)."""
    out = Path(cfg.out)
    ckpt = out / "checkpoint"
    if main:
        prepare_output_dir(out)
    found = ckpt_io.find_checkpoint(ckpt)
    metrics = out / ckpt_io.METRICS_FILE
    if resume:
        if found is None:
            what = "only incomplete checkpoint folders" if ckpt_io.leftovers(ckpt) else "no checkpoint"
            raise FileFormatError(f"nothing to resume: {what} in {ckpt} (start without --resume)")
        state = ckpt_io.read_state(found[0])
        stored = state["config"]
        if stored.get("policy", "dp") != cfg.policy:
            raise ResumeError(
                f"{ckpt} was written for policy {stored.get('policy', 'dp')!r}, not {cfg.policy!r}"
            )
        if stored.get("data") != str(cfg.data) or stored.get("seed") != cfg.seed:
            raise ResumeError(
                f"{ckpt} was written for data {stored.get('data')!r} / seed "
                f"{stored.get('seed')}, not {str(cfg.data)!r} / {cfg.seed}"
            )
        ckpt_io.check_resume_settings(ckpt, stored, cfg.to_dict())
        if main:
            ckpt_io.recover_checkpoint(ckpt)
            ckpt_io.truncate_metrics(metrics, int(state["step"]))
        return state
    if found is not None or ckpt_io.leftovers(ckpt):
        if not overwrite:
            at = f" (step {found[1]})" if found is not None else ""
            raise ResumeError(
                f"{out} already holds a checkpoint{at}; pass --resume to continue it, --overwrite to "
                "start again there, or use another --out"
            )
        if main:
            ckpt_io.remove_checkpoints(ckpt)
    if main and metrics.exists():
        metrics.unlink()  # the rows of an earlier run (or one killed before its first checkpoint)
    return None


def _datasets(cfg: TrainConfig, policy_cfg: Any) -> tuple[EpisodeWindows, EpisodeWindows | None]:
    """Training and validation windows; every episode (validation ones too) is checked when read
    (finite, bounded, SPD BMEs) and for the widths of the first one and the policy's actions."""
    episodes = _read_episodes(cfg, tuple(policy_cfg.cameras))
    train_idx, val_idx = split_episodes(list(range(len(episodes))), cfg.val_fraction, cfg.seed)
    train_eps, val_eps = [episodes[i] for i in train_idx], [episodes[i] for i in val_idx]
    check_widths(train_eps + val_eps, policy_cfg.action_dim)
    kw = policy_cfg.window_kwargs()
    return EpisodeWindows(train_eps, **kw), (EpisodeWindows(val_eps, **kw) if val_eps else None)


def _read_episodes(cfg: TrainConfig, cameras: tuple[str, ...]) -> list[Episode]:
    """Every episode of `cfg.data` at the policy rate, in file order. Native episodes (HDF5 at 10 Hz,
    as `manidp demos` and `manidp convert --to hdf5 --fps 10` write them) are read as they are;
    ALOHA / X-Trainer recordings and LeRobot datasets go through their readers and are brought to
    10 Hz (BMEs computed on `cfg.robot` where the files have none)."""
    fmt = cfg.data_format or detect_format(cfg.data)
    if fmt == "hdf5" and Path(cfg.data).is_dir() and hdf5_at_policy_rate(cfg.data):
        return [
            load_episode(f, robot=cfg.robot, kind=cfg.kind, cameras=cameras) for f in episode_files(cfg.data)
        ]
    return load_training_episodes(cfg.data, fmt, robot=cfg.robot, kind=cfg.kind, cameras=cameras)


def _policy_config(cfg: TrainConfig, **fields: Any) -> Any:
    config_cls, _ = policy_classes(cfg.policy)
    try:
        return config_cls.preset(cfg.preset, **{**fields, **cfg.policy_overrides})
    except (TypeError, ValueError) as err:
        raise InvalidInputError(
            f"policy settings {cfg.policy_overrides} / preset {cfg.preset!r}: {err}"
        ) from err


def _stored_policy_config(ckpt: Path, state: dict[str, Any], policy: str) -> Any:
    config_cls, _ = policy_classes(policy)
    try:
        return config_cls.from_dict(state["policy_config"])
    except (TypeError, ValueError) as err:
        raise FileFormatError(f"{ckpt / 'state.json'}: bad policy_config ({err})") from err


def make_accelerator() -> Accelerator:
    """The process's Accelerator; on a machine without CUDA it must be told to use the CPU, or a
    multi-process launch is not recognised as distributed (it then runs over gloo)."""
    return Accelerator(cpu=not torch.cuda.is_available())


def train(
    cfg: TrainConfig,
    resume: bool = False,
    progress: bool = True,
    accelerator: Accelerator | None = None,
    overwrite: bool = False,
) -> torch.nn.Module:
    """Train (or resume) and return the (EMA) policy, also saved in OUT/policy (by the main process).
    `overwrite` lets a new run replace the checkpoint and metrics an earlier run left in OUT."""
    cfg.check()
    accelerator = accelerator or make_accelerator()
    rank, world, main = accelerator.process_index, accelerator.num_processes, accelerator.is_main_process
    if cfg.batch_size % world:
        raise InvalidInputError(f"batch_size {cfg.batch_size} must be divisible by the {world} processes")
    out = Path(cfg.out)
    ckpt = out / "checkpoint"
    # the main process checks and repairs OUT first; the others then read the repaired folder
    state = _prepare_out(cfg, resume, overwrite, main=True) if main else None
    accelerator.wait_for_everyone()
    if not main:
        state = _prepare_out(cfg, resume, overwrite, main=False)
    torch.manual_seed(cfg.seed)
    probe = _policy_config(cfg)
    train_set, val_set = _datasets(cfg, probe)
    obs_dims = {k: int(train_set.features[0][k].shape[-1]) for k in ("qpos", "bme_log", "object_state")}
    policy_cfg = _policy_config(cfg, obs_dims=obs_dims)
    if state is not None and _stored_policy_config(ckpt, state, cfg.policy) != policy_cfg:
        raise FileFormatError(
            f"{ckpt} was written with another policy config; start a new run or pass the same one"
        )
    _, policy_cls = policy_classes(cfg.policy)
    policy = policy_cls(policy_cfg, policy_cls.fit_normalizers(train_set))
    opt = {
        "lr": cfg.lr,
        "weight_decay": cfg.weight_decay,
        "schedule": "cosine",
        **policy_cfg.training_preset(),
    }
    # fused: one kernel for all parameters, about 3x faster than the per-parameter loop on CPU
    optimizer = torch.optim.AdamW(
        policy.model.parameters(), lr=opt["lr"], weight_decay=opt["weight_decay"], fused=True
    )
    warmup = min(cfg.warmup_steps, cfg.steps // 10)
    scheduler = get_scheduler(
        opt["schedule"], optimizer, num_warmup_steps=warmup, num_training_steps=cfg.steps
    )
    use_ema = policy_cfg.uses_ema if cfg.ema is None else cfg.ema
    ema = (
        EMAModel(policy.model.parameters(), power=cfg.ema_power, decay=cfg.ema_max_decay, use_ema_warmup=True)
        if use_ema
        else None
    )
    start = 0
    if state is not None:
        start = _load_checkpoint(ckpt, state, policy, ema, optimizer, scheduler)
    net = policy.model.to(accelerator.device)
    if ema is not None:
        ema.to(accelerator.device)
    # the LR scheduler stays unwrapped: one step per optimisation step whatever the process count
    policy.model, optimizer = accelerator.prepare(net, optimizer)
    device = accelerator.device
    metrics = (out / ckpt_io.METRICS_FILE).open("a", encoding="utf-8") if main else None
    tracker = Tracker(cfg.log, out, cfg.to_dict()) if (main and cfg.log) else None
    bar = tqdm(
        range(start, cfg.steps), initial=start, total=cfg.steps, desc="train", disable=not (progress and main)
    )
    to_device = lambda b: {k: v.to(device) for k, v in b.items()}  # noqa: E731
    try:
        for step in bar:
            gen = _step_generator(cfg.seed, step, rank)
            batch = to_device(_batch(train_set, cfg.batch_size // world, gen))
            loss = policy.compute_loss(batch, gen)
            if not torch.isfinite(loss):
                raise InvalidInputError(
                    f"training diverged: the loss is {loss.item()} at step {step + 1} (lr {cfg.lr}); "
                    f"{ckpt} holds the last checkpoint"
                )
            optimizer.zero_grad()
            accelerator.backward(loss)
            optimizer.step()
            scheduler.step()
            if ema is not None:
                ema.step(net.parameters())
            bar.set_postfix(loss=f"{loss.item():.4f}")
            done = step + 1
            if done % cfg.log_every == 0 or done == cfg.steps:
                row = {"step": done, "loss": loss.item(), "lr": scheduler.get_last_lr()[0]}
                if val_set is not None:
                    with torch.no_grad():
                        vgen = _step_generator(cfg.seed + 1, 0)
                        row["val_loss"] = ckpt_io.json_number(
                            policy.compute_loss(to_device(_batch(val_set, cfg.batch_size, vgen)), vgen).item()
                        )
                if metrics is not None:
                    metrics.write(json.dumps(row, allow_nan=False) + "\n")
                    metrics.flush()
                if tracker is not None:
                    tracker.log(row, done)
            if done % cfg.checkpoint_every == 0 or done == cfg.steps:
                if main:
                    _save_checkpoint(ckpt, net, policy, ema, optimizer, scheduler, done, cfg)
                accelerator.wait_for_everyone()
    finally:
        if metrics is not None:
            metrics.close()
        if tracker is not None:
            tracker.close()
        bar.close()
    policy.model = net
    if world > 1:
        sums = accelerator.gather(_weights_checksum(net).reshape(1).to(device)).cpu().tolist()
        if main:
            write_json_atomic(
                out / "ddp.json",
                {"world_size": world, "weights_checksum_per_rank": sums, "identical": len(set(sums)) == 1},
            )
    if ema is not None:
        ema.copy_to(net.parameters())
    policy.to("cpu")
    if main:
        policy.save_pretrained(out / "policy")
    accelerator.wait_for_everyone()
    return policy
