"""What a task declares and does."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import mujoco
import numpy as np

from manidp.errors import InvalidInputError

LIMITS = ("torque", "speed")
LOADS = ("relative", "right")


@dataclass(frozen=True)
class TaskInfo:
    """A task's declaration.

    coordination: "symmetric" (BAM) or "asymmetric" (BRM).
    directions: (k, 3) unit task directions in the ellipsoid's frame (world for BAM, left
        end-effector for BRM); kinds: "force" or "velocity" per direction; demands: what the task
        needs along each (N or m/s, in the ellipsoid's convention: BAM shares a load between the
        hands), for the capacity TCI (see manidp.manipulability.tci).
    episode_steps: control steps at 10 Hz; difficulty: (low, high) of the hidden parameter.
    limit: the joint limit that decides the task, "torque" or "speed": the one the mechanism check
        (`capacity_rescue` of `manidp.sim.validate`) raises tenfold, expecting the incompatible
        posture to succeed then.
    load: which joints carry the demands, for the capacity TCI of an asymmetric (BRM) task.
        "relative" (default): a force between the hands (pressing a sponge on the held plate,
        pulling a plug from the held socket): a relative wrench loads both arms, so the capacity
        comes from the whole BRM. "right": an external load on the right hand alone (a bottle's
        weight): only the right arm's joints carry it, so the capacity comes from the right arm's
        part of the BRM (the right columns of J_rel, in the left end-effector frame).
    load_point: (3,) m, where the demand acts in the right end-effector frame (offset from the
        end-effector site, e.g. the centre of a held bottle): the capacity is that of a force at
        this point, whose moment about the site the joints carry too.
    loose_objects / fixtures: names of the bodies whose pose the reset randomises, loose ones
        (placed over at least 10 x 20 cm of the table) and fixtures (at least +-5 cm); yaw_range
        (rad): the half-range of the loose objects' yaw (0 where the task allows none). The tests
        measure these ranges over many resets.
    """

    name: str
    coordination: str
    representation: str
    directions: tuple[tuple[float, float, float], ...]
    kinds: tuple[str, ...]
    demands: tuple[float, ...]
    episode_steps: int
    difficulty: tuple[float, float]
    difficulty_name: str
    object_state: str
    description: str
    limit: str = "torque"
    load: str = "relative"
    load_point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    loose_objects: tuple[str, ...] = ()
    fixtures: tuple[str, ...] = ()
    yaw_range: float = 0.0

    def __post_init__(self) -> None:
        if self.limit not in LIMITS:
            raise InvalidInputError(f"task {self.name!r}: limit must be one of {LIMITS}, got {self.limit!r}")
        if self.load not in LOADS:
            raise InvalidInputError(f"task {self.name!r}: load must be one of {LOADS}, got {self.load!r}")
        if len(self.load_point) != 3 or not np.isfinite(self.load_point).all():
            raise InvalidInputError(
                f"task {self.name!r}: load_point must be 3 finite numbers (m), got {self.load_point!r}"
            )
        moved = self.load != "relative" or any(self.load_point)
        if moved and self.representation != "brm":
            raise InvalidInputError(
                f"task {self.name!r}: load and load_point apply to BRM tasks, not {self.representation!r}"
            )


class Task(ABC):
    """A task adds its objects to the scene, randomises them per episode and judges success."""

    info: TaskInfo

    @abstractmethod
    def add_objects(self, spec: mujoco.MjSpec) -> None:
        """Add bodies and geoms to the scene spec before compiling."""

    def bind(self, model: mujoco.MjModel) -> None:
        """Look up ids in the compiled model (called once)."""
        return None

    @abstractmethod
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Randomise the objects' poses (in `data`) and reset the task's own state. The hidden
        difficulty is not set here: the environment draws it (`sample_difficulty`) and applies it
        (`apply_difficulty`) only after the scene has settled, so that it never shows in the first
        observation."""

    def sample_difficulty(self, rng: np.random.Generator) -> float:
        """Draw the hidden difficulty (uniform over `info.difficulty` by default)."""
        return float(rng.uniform(*self.info.difficulty))

    @abstractmethod
    def apply_difficulty(self, model: mujoco.MjModel, data: mujoco.MjData, value: float) -> None:
        """Set the hidden difficulty `value` in the model (mass, friction loss, ...)."""

    @abstractmethod
    def expert_phases(self, arm, obs: dict, style) -> list:
        """The closed-loop expert's phases (`manidp.sim.experts.Phase`) for an episode whose first
        observation is `obs`, for the operator `style` (`manidp.sim.teleop.OperatorStyle`)."""

    @abstractmethod
    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """The task's object observation (documented in `info.object_state`)."""

    @abstractmethod
    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        """Success test from the simulator's state."""

    def initial_arm_qpos(self, arm, rng: np.random.Generator) -> np.ndarray | None:
        """Start posture of the 12 arm joints (left, right) before the environment's jitter, or None
        for the robot's home posture."""
        return None

    def physics_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Called after every physics step (e.g. to accumulate wiping)."""
        return None
