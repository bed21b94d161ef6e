"""The benchmark's tasks; each declares its coordination, representation, TCI directions,
success test, randomisation and episode length."""

from manidp.sim.tasks.base import Task, TaskInfo
from manidp.sim.tasks.box_lifting import BoxLifting
from manidp.sim.tasks.charger_plugging import ChargerPlugging
from manidp.sim.tasks.plate_wiping import PlateWiping
from manidp.sim.tasks.plug_removal import PlugRemoval

TASKS: dict[str, type[Task]] = {
    "box_lifting": BoxLifting,
    "plate_wiping": PlateWiping,
    "plug_removal": PlugRemoval,
    "charger_plugging": ChargerPlugging,
}

__all__ = ["TASKS", "BoxLifting", "ChargerPlugging", "PlateWiping", "PlugRemoval", "Task", "TaskInfo"]
