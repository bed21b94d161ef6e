"""What `manidp bench` runs: tasks, methods, data, training, tuning and test seeds (JSON-serialisable).

Seeds: demonstrations 0, 1, ... (successful ones kept), validation episodes for the choice of
lambda from VAL_SEED = 40000, test episodes from `manidp.eval.policy_eval.EVAL_SEED` = 30000.
Settings are chosen on validation seeds and reported on test seeds, never the other way.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from manidp.errors import InvalidInputError
from manidp.eval.policy_eval import EVAL_SEED
from manidp.sim.demos import LENGTH_CHOICES, POSTURE_CHOICES
from manidp.sim.tasks import TASKS

VAL_SEED = 40_000
METHODS = ("act", "dp", "gmr", "manidp")
DEVICES = ("cpu", "cuda")
PRESETS = ("demo", "full")


@dataclass
class TrainSettings:
    """One learned method's training run (see `manidp.train.TrainConfig`)."""

    steps: int
    batch_size: int = 64
    lr: float = 3e-4
    warmup_steps: int = 300
    checkpoint_every: int = 500
    policy_overrides: dict[str, Any] = field(default_factory=dict)

    def check(self, name: str) -> None:
        for key in ("steps", "batch_size", "checkpoint_every"):
            value = getattr(self, key)
            if not isinstance(value, int) or value < 1:
                raise InvalidInputError(f"{name}.{key} must be a positive integer, got {value!r}")
        if not isinstance(self.warmup_steps, int) or self.warmup_steps < 0:
            raise InvalidInputError(f"{name}.warmup_steps must be an integer >= 0, got {self.warmup_steps!r}")
        if not (isinstance(self.lr, int | float) and math.isfinite(self.lr) and self.lr > 0):
            raise InvalidInputError(f"{name}.lr must be a finite number > 0, got {self.lr!r}")


@dataclass(frozen=True)
class GuidanceSetting:
    """One further guidance variant in ManiDP's validation grid, beside the paper's (`scales` with
    `guidance_variant`): `manidp.policies.guidance.GuidanceConfig`'s variant, step window and
    objective, tried at each of its own `scales` (lambda > 0; lambda 0 is DP, always in the grid).
    `name` names its folders (OUT/<task>/tune/<name>/scale_<l>/)."""

    name: str
    variant: str = "tweedie"
    window: int | None = None
    objective: str = "bme"
    scales: tuple[float, ...] = (0.1,)

    def __post_init__(self) -> None:
        object.__setattr__(self, "scales", tuple(float(s) for s in self.scales))

    def check(self) -> None:
        from manidp.manipulability.objective import OBJECTIVES
        from manidp.policies.guidance import VARIANTS

        where = f"guidance_grid entry {self.name!r}"
        if not (isinstance(self.name, str) and self.name.isidentifier() and self.name != "paper"):
            raise InvalidInputError(f"{where}: name must be an identifier other than 'paper'")
        if self.variant not in VARIANTS:
            raise InvalidInputError(f"{where}: variant must be one of {list(VARIANTS)}, got {self.variant!r}")
        if self.window is not None and (
            isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1
        ):
            raise InvalidInputError(
                f"{where}: window must be a positive integer or None, got {self.window!r}"
            )
        if self.objective not in OBJECTIVES:
            raise InvalidInputError(
                f"{where}: objective must be one of {list(OBJECTIVES)}, got {self.objective!r}"
            )
        if not self.scales or any(not math.isfinite(s) or s <= 0 for s in self.scales):
            raise InvalidInputError(f"{where}: scales must be finite numbers > 0, got {list(self.scales)}")
        if len(set(self.scales)) != len(self.scales):
            raise InvalidInputError(f"{where}: scales must be distinct, got {list(self.scales)}")

    def guidance(self) -> dict[str, Any]:
        """The GuidanceConfig fields this setting changes (scale apart)."""
        return {"variant": self.variant, "window": self.window, "objective": self.objective}


@dataclass
class BenchConfig:
    """The benchmark's settings. `workers` (parallel processes), `threads` (per job; default the
    cores divided by the jobs that run at once, evaluation jobs 1) and `ray` (a Ray address, "" for
    a local instance, None for the process pool) change how the jobs run, not what they compute,
    so they are not part of any stage's settings and may differ between a run and its resume."""

    preset: str = "demo"
    tasks: tuple[str, ...] = ("box_lifting",)
    methods: tuple[str, ...] = ("dp", "gmr", "manidp")
    n_demos: int = 30
    demo_posture: str = "mixed"
    demo_length: str = "done"  # manidp.sim.demos.DemoConfig.length
    trials: int = 50
    val_trials: int = 10
    scales: tuple[float, ...] = (0.0, 0.5, 1.0)
    guidance_variant: str = "mean"
    guidance_grid: tuple[GuidanceSetting, ...] = ()
    profile_select: str = "best-tci:5"
    profile_components: int = 5
    profile_source: str | None = None  # "actions" / "qpos"; None: manidp.data.expert_profile's default
    profile_shift: int | None = None  # control steps; None: the default
    gmr_components: int = 5
    dp: TrainSettings = field(default_factory=lambda: TrainSettings(steps=3000))
    act: TrainSettings = field(default_factory=lambda: TrainSettings(steps=1000, warmup_steps=100))
    device: str = "cpu"
    network_preset: str = "cpu"
    train_seed: int = 0
    sampling_seed: int = 0
    test_seed: int = EVAL_SEED
    val_seed: int = VAL_SEED
    eval_chunk: int = 10
    videos: int = 1
    plots: bool = True
    workers: int | None = None
    threads: int | None = None
    ray: str | None = None

    def __post_init__(self) -> None:
        self.tasks = tuple(self.tasks)
        self.methods = tuple(self.methods)
        self.scales = tuple(float(s) for s in self.scales)
        self.guidance_grid = tuple(
            GuidanceSetting(**g) if isinstance(g, dict) else g for g in self.guidance_grid
        )
        for name in ("dp", "act"):
            value = getattr(self, name)
            if isinstance(value, dict):
                setattr(self, name, TrainSettings(**value))

    # ----------------------------------------------------------- checks
    def check(self) -> None:
        """InvalidInputError naming the first setting no run can use."""
        if not self.tasks:
            raise InvalidInputError("tasks must name at least one task")
        unknown = [t for t in self.tasks if t not in TASKS]
        if unknown or len(set(self.tasks)) != len(self.tasks):
            raise InvalidInputError(
                f"tasks {list(self.tasks)}: expected distinct names of {sorted(TASKS)}"
                + (f"; unknown {unknown}" if unknown else "")
            )
        bad = [m for m in self.methods if m not in METHODS]
        if not self.methods or bad or len(set(self.methods)) != len(self.methods):
            raise InvalidInputError(
                f"methods {list(self.methods)}: expected distinct names of {list(METHODS)}"
            )
        for name in ("n_demos", "trials", "val_trials", "profile_components", "gmr_components", "eval_chunk"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise InvalidInputError(f"{name} must be a positive integer, got {value!r}")
        for name in ("train_seed", "sampling_seed", "test_seed", "val_seed", "videos"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                raise InvalidInputError(f"{name} must be an integer >= 0, got {value!r}")
        for name in ("workers", "threads"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise InvalidInputError(f"{name} must be a positive integer, got {value!r}")
        if not self.scales or any(not math.isfinite(s) or s < 0 for s in self.scales):
            raise InvalidInputError(f"scales must be finite numbers >= 0, got {list(self.scales)}")
        if len(set(self.scales)) != len(self.scales):
            raise InvalidInputError(f"scales must be distinct, got {list(self.scales)}")
        if self.profile_source not in (None, "actions", "qpos"):
            raise InvalidInputError(
                f"profile_source must be 'actions', 'qpos' or None, got {self.profile_source!r}"
            )
        if self.profile_shift is not None and (
            not isinstance(self.profile_shift, int) or self.profile_shift < 0
        ):
            raise InvalidInputError(
                f"profile_shift must be an integer >= 0 or None, got {self.profile_shift!r}"
            )
        if self.demo_posture not in POSTURE_CHOICES:
            raise InvalidInputError(
                f"demo_posture must be one of {list(POSTURE_CHOICES)}, got {self.demo_posture!r}"
            )
        if self.demo_length not in LENGTH_CHOICES:
            raise InvalidInputError(
                f"demo_length must be one of {list(LENGTH_CHOICES)}, got {self.demo_length!r}"
            )
        if self.guidance_variant not in ("mean", "eps"):
            raise InvalidInputError(
                f"guidance_variant must be 'mean' or 'eps', got {self.guidance_variant!r}"
            )
        if self.device not in DEVICES:
            raise InvalidInputError(f"device must be one of {list(DEVICES)}, got {self.device!r}")
        if self.network_preset not in ("cpu", "paper"):
            raise InvalidInputError(f"network_preset must be 'cpu' or 'paper', got {self.network_preset!r}")
        if self.preset not in (*PRESETS, "custom"):
            raise InvalidInputError(f"preset must be one of {list(PRESETS)}, got {self.preset!r}")
        test_end, val_end = self.test_seed + self.trials, self.val_seed + self.val_trials
        if self.test_seed < val_end and self.val_seed < test_end:
            raise InvalidInputError(
                f"test seeds {self.test_seed}..{test_end - 1} and validation seeds {self.val_seed}.."
                f"{val_end - 1} overlap; settings must be chosen on seeds the results are not reported on"
            )
        for g in self.guidance_grid:
            if not isinstance(g, GuidanceSetting):
                raise InvalidInputError(f"guidance_grid entries must be guidance settings, got {g!r}")
            g.check()
        names = [g.name for g in self.guidance_grid]
        if len(set(names)) != len(names):
            raise InvalidInputError(f"guidance_grid names must be distinct, got {names}")
        self.dp.check("dp")
        self.act.check("act")

    # ----------------------------------------------------------- derived
    def kind(self, task: str) -> str:
        """The task's ellipsoid: "bam" (symmetric) or "brm" (asymmetric)."""
        return TASKS[task].info.representation

    @property
    def learned(self) -> tuple[str, ...]:
        """The networks to train: "dp" (shared by DP and ManiDP) and "act", as the methods need."""
        need = {"dp"} if {"dp", "manidp"} & set(self.methods) else set()
        need |= {"act"} & set(self.methods)
        return tuple(m for m in ("dp", "act") if m in need)

    # ----------------------------------------------------------- JSON
    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["tasks"], d["methods"], d["scales"] = list(self.tasks), list(self.methods), list(self.scales)
        d["guidance_grid"] = [{**asdict(g), "scales": list(g.scales)} for g in self.guidance_grid]
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BenchConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InvalidInputError(f"unknown bench settings {unknown}; expected some of {sorted(known)}")
        return cls(**data)

    def with_changes(self, **changes: Any) -> BenchConfig:
        """A copy with some fields replaced (None values are ignored)."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


FULL_GUIDANCE_GRID = (
    GuidanceSetting("tweedie_late", variant="tweedie", window=5, objective="bme", scales=(0.03, 0.1, 0.3)),
    GuidanceSetting(
        "torque_late", variant="tweedie", window=5, objective="torque_bme", scales=(0.03, 0.1, 0.3)
    ),
)
"""The full preset's further guidance settings (beside the paper's at its `scales`)."""


def preset(name: str, device: str = "cpu") -> BenchConfig:
    """The named preset.

    full: the paper's protocol: 100 mixed-posture demonstrations per task, all six tasks, the four
    methods, 50 test trials (seeds 30000-30049); ManiDP's guidance chosen on 20 validation episodes
    per cell (seeds 40000-40019, the same seeds for every cell, so the choice is paired) from
    `FULL_GUIDANCE_GRID`: DP (lambda 0), the paper's guidance at lambda 0.25, 0.5, 1, and Tweedie
    guidance on the last 5 of the 10 denoising steps, of the BME and of the torque-aware ellipsoid,
    each at lambda 0.03, 0.1, 0.3 (its push per unit lambda is about ten times the paper's:
    benchmarks/guidance_push.py); DP 8000 steps at batch 64, lr 3e-4, 300 warm-up steps and ACT
    2000 steps at batch 64, lr 3e-4, 100 warm-up steps (the issue-11 runs); GMM-GMR K = 5; the
    networks' `cpu` presets on the CPU and their `paper` presets with device "cuda".

    demo: box lifting only, DP / ManiDP / GMM-GMR, small enough to run on a 2-core CPU machine in
    about 20 minutes from nothing (see the README for the measured time and table).
    """
    if device not in DEVICES:
        raise InvalidInputError(f"device must be one of {list(DEVICES)}, got {device!r}")
    network = "paper" if device == "cuda" else "cpu"
    if name == "full":
        return BenchConfig(
            preset="full",
            tasks=tuple(TASKS),
            methods=METHODS,
            n_demos=100,
            trials=50,
            val_trials=20,
            scales=(0.0, 0.25, 0.5, 1.0),
            guidance_grid=FULL_GUIDANCE_GRID,
            dp=TrainSettings(steps=8000, batch_size=64, lr=3e-4, warmup_steps=300),
            act=TrainSettings(steps=2000, batch_size=64, lr=3e-4, warmup_steps=100),
            device=device,
            network_preset=network,
        )
    if name == "demo":
        return BenchConfig(
            preset="demo",
            tasks=("box_lifting",),
            methods=("dp", "gmr", "manidp"),
            n_demos=50,
            trials=50,
            val_trials=10,
            scales=(0.0, 0.5, 1.0),
            dp=TrainSettings(steps=4000, batch_size=64, lr=3e-4, warmup_steps=300),
            act=TrainSettings(steps=1000, batch_size=64, lr=3e-4, warmup_steps=100),
            device=device,
            network_preset=network,
        )
    raise InvalidInputError(f"preset must be one of {list(PRESETS)}, got {name!r}")
