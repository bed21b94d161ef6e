"""Training checkpoints on disk: atomic save, crash recovery, checked loading, metrics truncation.

A checkpoint is a folder `OUT/checkpoint/` holding model.safetensors, ema.safetensors,
optimizer.pt (tensors only, read with weights_only=True) and state.json (step, LR schedule,
config), which is written last: a folder whose state.json parses holds all four files.

Saving writes `checkpoint.tmp/`, then renames `checkpoint` -> `checkpoint.old`, `checkpoint.tmp`
-> `checkpoint`, and removes `checkpoint.old`. A process killed at any point leaves at least one
complete folder among the three; `recover_checkpoint` keeps the complete one with the highest
step as `checkpoint` and removes the rest (a leftover `.old` next to a complete `checkpoint` is
removed before every save, so it never blocks one).
"""

from __future__ import annotations

import json
import math
import os
import pickle
import shutil
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from manidp.errors import FileFormatError, ResumeError
from manidp.utils.io import read_json, read_jsonl, rewrite_lines, write_json_atomic

FILES = ("model.safetensors", "optimizer.pt", "state.json")  # plus ema.safetensors for runs with EMA
STATE_FILE = "state.json"
METRICS_FILE = "metrics.jsonl"
RESUME_KEYS = (
    "data",
    "seed",
    "preset",
    "steps",
    "batch_size",
    "lr",
    "weight_decay",
    "warmup_steps",
    "ema_power",
    "ema_max_decay",
    "ema",
    "policy",
    "val_fraction",
    "robot",
    "kind",
    "policy_overrides",
)
"""TrainConfig fields a resumed run must share with its checkpoint (the others, how often to log
and to checkpoint, may change). `steps` is among them: the cosine schedule of the steps already
taken depends on it, so a longer run would not match an uninterrupted one."""


def siblings(folder: Path) -> tuple[Path, Path]:
    """(folder.tmp, folder.old)."""
    return folder.with_name(folder.name + ".tmp"), folder.with_name(folder.name + ".old")


def complete_step(folder: Path) -> int | None:
    """The step of a complete checkpoint folder, or None (missing, partial, unreadable state.json)."""
    if not all((folder / name).is_file() for name in FILES):
        return None
    try:
        state = json.loads((folder / STATE_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if isinstance(state, dict) and state.get("ema_optimization_step") is not None:
        if not (folder / "ema.safetensors").is_file():
            return None
    step = state.get("step") if isinstance(state, dict) else None
    return step if isinstance(step, int) and step >= 0 else None


def find_checkpoint(folder: Path) -> tuple[Path, int] | None:
    """The complete folder among `folder`, its .tmp and its .old with the highest step (`folder`
    first on a tie), with that step; None when none is complete. Reads only."""
    best = None
    for rank, path in enumerate((folder, *siblings(folder))):
        step = complete_step(path)
        if step is not None and (best is None or step > best[1]):
            best = (path, step, rank)
    return None if best is None else (best[0], best[1])


def leftovers(folder: Path) -> list[Path]:
    """Which of `folder`, .tmp and .old exist."""
    return [p for p in (folder, *siblings(folder)) if p.exists()]


def recover_checkpoint(folder: Path) -> int | None:
    """Make the best complete folder (see `find_checkpoint`) `folder` and remove the others; the
    step, or None when there is no complete one (then nothing is touched)."""
    found = find_checkpoint(folder)
    if found is None:
        return None
    best, step = found
    for path in leftovers(folder):
        if path != best:
            shutil.rmtree(path)  # `best` stays complete whatever is interrupted here
    if best != folder:
        os.replace(best, folder)
    return step


def remove_checkpoints(folder: Path) -> None:
    for path in leftovers(folder):
        shutil.rmtree(path)


def save_checkpoint(
    folder: Path,
    model: dict[str, torch.Tensor],
    ema: dict[str, torch.Tensor] | None,
    optimizer: dict[str, Any],
    state: dict[str, Any],
) -> None:
    """Write a checkpoint (state must hold "step"; `ema` None for a run without EMA) into
    folder.tmp, then swap it in."""
    tmp, old = siblings(folder)
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_file({k: v.detach().cpu().contiguous() for k, v in model.items()}, str(tmp / "model.safetensors"))
    if ema is not None:
        save_file({k: v.detach().cpu().contiguous() for k, v in ema.items()}, str(tmp / "ema.safetensors"))
    torch.save(optimizer, tmp / "optimizer.pt")
    write_json_atomic(tmp / STATE_FILE, state)  # last: its presence marks the folder complete
    if old.exists():  # left by a run killed while removing it; `folder` or `tmp` is complete
        shutil.rmtree(old)
    if folder.exists():
        os.replace(folder, old)
    os.replace(tmp, folder)
    shutil.rmtree(old, ignore_errors=True)


def read_state(folder: Path) -> dict[str, Any]:
    """state.json of a checkpoint, checked for the keys a resume needs."""
    path = folder / STATE_FILE
    state = read_json(path, "checkpoint state")
    need = ("step", "scheduler", "ema_optimization_step", "config", "policy_config")
    missing = [k for k in need if not isinstance(state, dict) or k not in state]
    if missing:
        raise FileFormatError(f"{path} lacks {missing}; it is not a manidp training checkpoint")
    return state


def load_tensors(path: Path) -> dict[str, torch.Tensor]:
    """A safetensors file; a truncated or foreign file raises FileFormatError naming it."""
    try:
        return load_file(str(path))
    except (SafetensorError, OSError) as err:
        raise FileFormatError(f"{path} is not a readable safetensors file ({err})") from err


def load_optimizer_state(path: Path) -> dict[str, Any]:
    """optimizer.pt, tensors only (weights_only=True: nothing else is unpickled)."""
    try:
        state = torch.load(path, weights_only=True)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError) as err:
        reason = str(err).split(". ")[0]  # torch's first sentence; the rest is advice
        raise FileFormatError(f"{path} is not a readable optimizer state ({reason})") from err
    if not isinstance(state, dict) or "state" not in state or "param_groups" not in state:
        raise FileFormatError(f"{path} is not an optimizer state (no 'state' / 'param_groups')")
    return state


# values of settings that checkpoints written before the setting existed stand for
LEGACY_DEFAULTS: dict[str, Any] = {"policy": "dp", "ema": None}


def settings_diff(stored: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """'key: stored -> current' for each of RESUME_KEYS that differs (compared as JSON)."""
    now = json.loads(json.dumps(current))
    old = {k: stored.get(k, LEGACY_DEFAULTS.get(k)) for k in RESUME_KEYS}
    return [f"{k} {old[k]!r} -> {now.get(k)!r}" for k in RESUME_KEYS if old[k] != now.get(k)]


def check_resume_settings(folder: Path, stored: dict[str, Any], current: dict[str, Any]) -> None:
    diff = settings_diff(stored, current)
    if diff:
        raise ResumeError(
            f"{folder} was written with other settings ({'; '.join(diff)}); resume with the same "
            "settings, or start a new run in another --out (or pass --overwrite without --resume)"
        )


def truncate_metrics(path: Path, step: int) -> list[dict[str, Any]]:
    """Keep the rows of metrics.jsonl with step <= `step` (a torn last line is dropped); the kept rows."""
    rows = read_jsonl(path, "metrics")
    keep = [r for r in rows if isinstance(r, dict) and isinstance(r.get("step"), int) and r["step"] <= step]
    if len(keep) != len(rows) or (path.exists() and not rows):
        rewrite_lines(path, [json.dumps(r, allow_nan=False) + "\n" for r in keep])
    return keep


def json_number(value: float) -> float | None:
    """A finite float, or None (JSON null) for NaN / inf."""
    value = float(value)
    return value if math.isfinite(value) else None
