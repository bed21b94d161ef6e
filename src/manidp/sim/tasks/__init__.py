"""The benchmark's tasks; each declares its coordination, representation, TCI directions,
success test, randomisation and episode length."""

from manidp.sim.tasks.base import Task, TaskInfo
from manidp.sim.tasks.box_lifting import BoxLifting

TASKS: dict[str, type[Task]] = {"box_lifting": BoxLifting}

__all__ = ["TASKS", "BoxLifting", "Task", "TaskInfo"]
