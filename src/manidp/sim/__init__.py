"""The MuJoCo bimanual benchmark: environment, tasks and scripted experts.

The environment, the tasks of `TASKS` (each registered with gymnasium as `gym_id(task)`, e.g.
manidp/BoxLifting-v1), scripted experts, demonstration recording, task validation and replays (see
the README for their status).
"""

import gymnasium as gym

from manidp.sim.env import BimanualEnv
from manidp.sim.experts import make_expert
from manidp.sim.tasks import TASKS

TASK_VERSION = "v1"


def gym_id(task: str) -> str:
    """The gymnasium id of a task: box_lifting -> manidp/BoxLifting-v1.

    v1 (this version): objects placed at the scale of standard benchmarks, held objects grasped in
    the episode, closed-loop teleoperator-like experts and a hidden demand on which posture acts as
    a margin. The v0 tasks (narrow placement, objects attached to the hands at reset) are gone:
    their ids are not registered, so an old script fails at `gym.make` instead of running tasks
    that behave differently."""
    return "manidp/" + "".join(word.capitalize() for word in task.split("_")) + f"-{TASK_VERSION}"


GYM_IDS = {task: gym_id(task) for task in TASKS}
for _task, _id in GYM_IDS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point="manidp.sim.env:BimanualEnv", kwargs={"task": _task})


def make(
    task: str,
    seed: int | None = None,
    cameras: tuple[str, ...] = (),
    image_size: tuple[int, int] = (240, 320),
    torque_scale: float = 1.0,
    speed_scale: float = 1.0,
    render_mode: str | None = None,
) -> BimanualEnv:
    """The gymnasium environment of `task` (one of `TASKS`); see `BimanualEnv` for the scales."""
    return BimanualEnv(
        task,
        seed=seed,
        cameras=cameras,
        image_size=image_size,
        torque_scale=torque_scale,
        speed_scale=speed_scale,
        render_mode=render_mode,
    )


__all__ = ["GYM_IDS", "TASKS", "TASK_VERSION", "BimanualEnv", "gym_id", "make", "make_expert"]
