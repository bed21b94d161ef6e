"""Experiment trackers beside `metrics.jsonl`: TensorBoard or Weights & Biases, through accelerate's
tracker classes. Offline by default: TensorBoard writes event files under OUT/tensorboard, and W&B
runs in offline mode (OUT/wandb) unless the user has set `WANDB_MODE` (e.g. `WANDB_MODE=online`).

A resumed run logs into the same place (TensorBoard adds an event file; W&B resumes the run whose
id is derived from the output folder), so the curves continue where they stopped."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

from manidp.errors import InvalidInputError

TRACKERS = ("tensorboard", "wandb")
_PACKAGE = {"tensorboard": "tensorboard", "wandb": "wandb"}
_EXTRA = {"tensorboard": "log", "wandb": "wandb"}


def check_tracker(name: str | None) -> None:
    """InvalidInputError unless `name` is None or a tracker whose package is installed."""
    if name is None:
        return
    if name not in TRACKERS:
        raise InvalidInputError(f"log must be one of {list(TRACKERS)} (or none), got {name!r}")
    try:
        __import__(_PACKAGE[name])
    except ModuleNotFoundError:
        raise InvalidInputError(
            f"--log {name} needs the {_PACKAGE[name]!r} package: pip install 'manidp[{_EXTRA[name]}]' "
            f"(or pip install {_PACKAGE[name]})"
        ) from None


def _plain(config: dict[str, Any]) -> dict[str, bool | int | float | str]:
    """Hyper-parameters as the trackers take them: scalars and strings only."""
    return {k: v if isinstance(v, bool | int | float | str) else str(v) for k, v in config.items()}


class Tracker:
    """One tracker of a training run (main process only). `log(row, step)` takes a metrics row."""

    def __init__(self, name: str, out: Path, config: dict[str, Any]) -> None:
        check_tracker(name)
        run_name = Path(out).resolve().name or "run"
        if name == "tensorboard":
            from accelerate.tracking import TensorBoardTracker

            self._tracker = TensorBoardTracker(run_name, Path(out) / "tensorboard")
        else:
            from accelerate.tracking import WandBTracker

            os.environ.setdefault("WANDB_MODE", "offline")
            run_id = hashlib.sha256(str(Path(out).resolve()).encode()).hexdigest()[:16]
            self._tracker = WandBTracker(
                run_name, dir=str(out), id=run_id, resume="allow", project="manidp", config=_plain(config)
            )
        self._tracker.start()
        if name == "tensorboard":
            self._tracker.writer.add_text("config", "\n".join(f"{k}: {v}" for k, v in _plain(config).items()))
        self.name = name

    def log(self, row: dict[str, Any], step: int) -> None:
        values = {k: v for k, v in row.items() if k != "step" and isinstance(v, int | float)}
        self._tracker.log(values, step=step)
        if self.name == "tensorboard":
            self._tracker.writer.flush()

    def close(self) -> None:
        self._tracker.finish()
