"""An evaluation's output folder: its episode records (`episodes.jsonl`, appended, resumable) and
the configuration they were computed with (`eval_config.json`). `check_folder` refuses a run whose
configuration differs from the stored one in any key, either way: a setting stored in the folder
but absent now (e.g. `safety` of a run with `--safety`) counts as a difference, so two
configurations never share one `episodes.jsonl`. A key absent on one side and null on the other
matches (older folders wrote some settings as null, or not at all).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from manidp.errors import FileFormatError, InvalidInputError
from manidp.utils.io import read_json, read_jsonl, write_json_atomic

EPISODES_FILE = "episodes.jsonl"
CONFIG_FILE = "eval_config.json"
SUMMARY_FILE = "summary.json"
RECORD_KEYS = ("seed", "success", "tci", "bme_distance", "difficulty", "steps", "wall_s")
"""The keys every record has; records written since the task figures also carry
`manidp.eval.episode_runner.TASK_KEYS`."""


def load_records(out: str | Path) -> list[dict[str, Any]]:
    """The records of `out/episodes.jsonl` (empty when there is none), in file order.

    A malformed last line (a run killed while writing it) is dropped from the file; a malformed
    line elsewhere raises FileFormatError."""
    return read_jsonl(Path(out) / EPISODES_FILE, "episode record", check=_check_record)


def _check_record(rec: Any) -> None:
    if not isinstance(rec, dict) or any(k not in rec for k in RECORD_KEYS):
        raise ValueError(f"incomplete record; expected JSON with keys {list(RECORD_KEYS)}")


def config_differences(stored: dict[str, Any], identity: dict[str, Any]) -> list[str]:
    """The keys whose values differ between a stored configuration and this run's, over the keys
    of both (absent and null are the same), sorted."""
    return sorted(k for k in {*stored, *identity} if stored.get(k) != identity.get(k))


def check_folder(out: Path, identity: dict[str, Any], have_records: bool) -> None:
    """Record `identity` in a fresh folder; refuse (InvalidInputError, one line naming the
    differing settings) a folder whose stored configuration differs from it, or whose records have
    no stored configuration."""
    path = out / CONFIG_FILE
    if not path.exists():
        if have_records:
            raise InvalidInputError(
                f"{out / EPISODES_FILE} exists but {path} does not, so its episodes cannot be checked "
                "against this evaluation; use another output folder"
            )
        write_json_atomic(path, identity)
        return
    stored = read_json(path, "evaluation config")
    if not isinstance(stored, dict):
        raise FileFormatError(
            f"{path} is not an evaluation config (a JSON object); use another output folder"
        )
    diff = config_differences(stored, identity)
    if diff:
        detail = "; ".join(_difference(k, stored.get(k), identity.get(k)) for k in diff)
        raise InvalidInputError(
            f"{out} holds an evaluation with another configuration ({detail}); refusing to mix them in "
            "one episodes.jsonl: use another output folder (or delete that one)"
        )


def _difference(key: str, there: Any, now: Any) -> str:
    """'key: A there, B now'; for two dicts only their differing entries (long values cut)."""
    if isinstance(there, dict) and isinstance(now, dict):
        subs = sorted(k for k in {*there, *now} if there.get(k) != now.get(k))
        return "; ".join(f"{key}.{k}: {_short(there.get(k))} there, {_short(now.get(k))} now" for k in subs)
    return f"{key}: {_short(there)} there, {_short(now)} now"


def _short(value: Any) -> str:
    """repr with hashes cut to 12 characters and lists of more than 3 items shown as [...]."""
    if isinstance(value, str) and len(value) > 16:
        return repr(value[:12] + "...")
    if isinstance(value, list) and len(value) > 3:
        return "[...]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k!r}: {_short(v)}" for k, v in value.items()) + "}"
    return repr(value)
