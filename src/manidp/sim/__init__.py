"""The MuJoCo bimanual benchmark: environment, tasks and scripted experts.

Part 1 of the benchmark: the environment, box lifting, plate wiping and plug removal, scripted
experts, demonstration recording, task validation and replays (see the README for their status).
"""

import gymnasium as gym

from manidp.sim.env import BimanualEnv
from manidp.sim.experts import make_expert
from manidp.sim.tasks import TASKS

GYM_IDS = {
    "box_lifting": "manidp/BoxLifting-v0",
    "plate_wiping": "manidp/PlateWiping-v0",
    "plug_removal": "manidp/PlugRemoval-v0",
    "charger_plugging": "manidp/ChargerPlugging-v0",
}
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
) -> BimanualEnv:
    """The gymnasium environment of `task` (one of `TASKS`); see `BimanualEnv` for the scales."""
    return BimanualEnv(
        task,
        seed=seed,
        cameras=cameras,
        image_size=image_size,
        torque_scale=torque_scale,
        speed_scale=speed_scale,
    )


__all__ = ["GYM_IDS", "TASKS", "BimanualEnv", "make", "make_expert"]
