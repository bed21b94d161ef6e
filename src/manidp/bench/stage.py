"""Stage records: a finished stage is skipped, a stage made with other settings is refused.

A stage writes into its own folder; `STAGE_FILE` there holds the settings it was made with and,
once it has finished, its result (a small JSON object) and its wall time. The record is written
(atomically) with `done: false` before the work starts, so a rerun with other settings is refused
even when the first run was killed halfway; the work itself resumes from what it left (demos,
training and evaluation resume on their own).
"""

from __future__ import annotations

import json
from pathlib import Path
from time import perf_counter
from typing import Any

from manidp.errors import FileFormatError, ResumeError
from manidp.utils.io import read_json, write_json_atomic

STAGE_FILE = "stage.json"


def _canonical(obj: Any) -> Any:
    """The value as JSON would give it back (tuples as lists), for comparisons."""
    return json.loads(json.dumps(obj, allow_nan=False))


def read_stage(folder: str | Path) -> dict[str, Any] | None:
    """The stage record in `folder`, or None when there is none."""
    path = Path(folder) / STAGE_FILE
    if not path.exists():
        return None
    record = read_json(path, "bench stage record")
    if not isinstance(record, dict) or not {"stage", "settings", "done"} <= set(record):
        raise FileFormatError(f"{path} is not a bench stage record (keys stage, settings, done expected)")
    return record


def _differences(there: Any, now: Any, prefix: str = "") -> list[str]:
    if isinstance(there, dict) and isinstance(now, dict):
        out = []
        for key in sorted({*there, *now}):
            out += _differences(there.get(key), now.get(key), f"{prefix}{key}.")
        return out
    return [] if there == now else [f"{prefix.rstrip('.')}: {there!r} there, {now!r} now"]


def check_stage(folder: str | Path, stage: str, settings: dict[str, Any]) -> dict[str, Any] | None:
    """The finished record of `stage` in `folder` (skip it), or None (run or resume it). A record
    made with other settings raises ResumeError naming the folder and the differing settings."""
    record = read_stage(folder)
    if record is None:
        return None
    wanted = _canonical(settings)
    if record["stage"] != stage or record["settings"] != wanted:
        diff = _differences(record["settings"], wanted) if record["stage"] == stage else []
        detail = "; ".join(diff[:4]) + (" ..." if len(diff) > 4 else "") or f"not the {stage} stage"
        raise ResumeError(
            f"{folder} holds the {record['stage']} stage of a bench run with other settings ({detail}); "
            "use another --out, or delete that folder to redo it"
        )
    return record if record["done"] else None


def start_stage(folder: str | Path, stage: str, settings: dict[str, Any]) -> float:
    """Record that `stage` is running in `folder` with `settings`; the start time (perf_counter)."""
    write_json_atomic(
        Path(folder) / STAGE_FILE, {"stage": stage, "settings": _canonical(settings), "done": False}
    )
    return perf_counter()


def finish_stage(
    folder: str | Path, stage: str, settings: dict[str, Any], result: dict[str, Any], started: float
) -> dict[str, Any]:
    """Record `stage` as finished with its `result`; the record."""
    record = {
        "stage": stage,
        "settings": _canonical(settings),
        "done": True,
        "seconds": round(perf_counter() - started, 3),
        "result": _canonical(result),
    }
    write_json_atomic(Path(folder) / STAGE_FILE, record)
    return record
