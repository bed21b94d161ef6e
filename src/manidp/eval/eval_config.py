"""What an evaluation runs (`EvalConfig`) and what its records depend on (`EvalConfig.identity`,
`policy_source`): the settings a resumed run in the same folder must match (`manidp.eval.run_folder`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from manidp.errors import InvalidInputError
from manidp.eval.task_metrics import PUSH_EFFORT
from manidp.sim.env import CONTROL_DT
from manidp.sim.scene import CAMERAS
from manidp.sim.tasks import TASKS

EVAL_SEED = 30_000
"""Episode i is seeded EVAL_SEED + i: disjoint from demonstrations (0 ...), validation (10 000 ...)
and replay checks (20 000 ...)."""
FPS = round(1.0 / CONTROL_DT)
CONFIG_FORMAT = "manidp.eval.policy_eval"  # the format tag of eval_config.json (kept as first written)


@dataclass
class EvalConfig:
    """What to evaluate and where.

    task: a name in `manidp.sim.tasks.TASKS`. episodes: seeds seed_base .. seed_base + episodes - 1,
    or, with `seed_list`, those seeds (e.g. a demonstration folder's: does the policy reproduce
    what it was trained on?), of which the first `episodes`.
    workers: processes (spawned; each builds its own policy and environment; 1 = in this process).
    video: record the first `video` episodes with `camera` (0 = none). cameras / image_size:
    cameras in the policy's observations (for image policies; also the video frame size).
    sampling_seed: mixed with each episode's seed to seed the policy's torch.Generator.
    label: the policy's name in the outputs (default: its `name` attribute, else its class name);
    name variants of one policy apart (e.g. guidance scales) so that their folders are not mixed.
    push_effort: the effort from which a step counts as pushing (`manidp.eval.task_metrics`).
    safety: the robot's safety limits (`SafetyLimits.to_dict()`) applied to every action as on a
    real robot (`manidp serve`); each record then says on how many steps a limit changed the action.
    policy_source: what else identifies the policy (e.g. fingerprints of its files and profile, as
    `manidp eval` records): a resumed run must match it, so two policies of one name never share
    a folder.
    """

    task: str
    episodes: int = 50
    out: Path = Path("runs/eval")
    seed_base: int = EVAL_SEED
    workers: int = 1
    video: int = 0
    camera: str = "angle"
    cameras: tuple[str, ...] = ()
    image_size: tuple[int, int] = (240, 320)
    sampling_seed: int = 0
    plot: bool = True
    label: str | None = None
    policy_source: dict[str, Any] | None = None
    push_effort: float = PUSH_EFFORT
    safety: dict[str, Any] | None = None
    seed_list: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        self.seed_list = tuple(int(s) for s in self.seed_list)
        self.out = Path(self.out)
        self.cameras = tuple(self.cameras)
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))

    @property
    def seeds(self) -> list[int]:
        """The environment seeds of the episodes, in order."""
        if self.seed_list:
            return list(self.seed_list[: max(self.episodes, 0)])
        return [self.seed_base + i for i in range(max(self.episodes, 0))]

    def check(self) -> None:
        if self.task not in TASKS:
            raise InvalidInputError(f"unknown task {self.task!r}; expected one of {sorted(TASKS)}")
        for name in ("episodes", "workers"):
            if int(getattr(self, name)) < 1:
                raise InvalidInputError(f"{name} must be at least 1, got {getattr(self, name)}")
        if any(s < 0 for s in self.seed_list) or len(set(self.seed_list)) != len(self.seed_list):
            shown = list(self.seed_list)[:10]
            raise InvalidInputError(f"seed_list must hold distinct seeds >= 0, got {shown}")
        if self.video < 0:
            raise InvalidInputError(f"video must be >= 0 (episodes to record), got {self.video}")
        bad = [c for c in (*self.cameras, *([self.camera] if self.video else [])) if c not in CAMERAS]
        if bad:
            raise InvalidInputError(f"unknown camera(s) {bad}; expected some of {list(CAMERAS)}")
        if min(self.image_size) < 1:
            raise InvalidInputError(f"image_size must be (height, width) > 0, got {self.image_size}")
        if not (math.isfinite(self.push_effort) and 0.0 <= self.push_effort <= 1.0):
            raise InvalidInputError(
                f"push_effort must be in [0, 1] (of a joint limit), got {self.push_effort}"
            )

    def identity(self, policy_name: str) -> dict[str, Any]:
        """What the records of a folder depend on; a resumed run must match it."""
        identity = {
            "format": CONFIG_FORMAT,
            "task": self.task,
            "episode_steps": TASKS[self.task].info.episode_steps,
            "seed_base": self.seed_base,
            "sampling_seed": self.sampling_seed,
            "policy": policy_name,
            "cameras": list(self.cameras),
            "image_size": list(self.image_size) if self.cameras else None,
            "policy_source": self.policy_source,
        }
        if self.push_effort != PUSH_EFFORT:  # only then, so folders written before it stay resumable
            identity["push_effort"] = self.push_effort
        if self.safety is not None:
            identity["safety"] = self.safety
        if self.seed_list:  # only then, as push_effort
            identity["seeds"] = self.seeds
        return identity


def policy_source(
    policy_dir: str | Path, profile: str | Path | None = None, guidance: str | None = None
) -> dict[str, str | None]:
    """What an evaluation's records depend on beyond the policy's name (`EvalConfig.policy_source`):
    fingerprints of the policy folder's files and of the profile file, and the guidance switch."""
    from manidp.utils.io import files_fingerprint

    files = sorted(p for p in Path(policy_dir).iterdir() if p.is_file() and not p.name.startswith("."))
    return {
        "policy_files_sha256": files_fingerprint(files),
        "profile_sha256": files_fingerprint([profile]) if profile is not None else None,
        "guidance": guidance,
    }
