"""Tasks: objects, randomisation, success, reward terms and scripted experts (docs/architecture.md §3)."""

from __future__ import annotations

from kgm3po.tasks.base import SPLITS, Expert, Task, TaskConfig
from kgm3po.tasks.open_cabinet import OpenCabinet
from kgm3po.tasks.pick_cube import PickCube
from kgm3po.tasks.pick_place import PickPlace
from kgm3po.tasks.po_pick import POPick
from kgm3po.tasks.po_pick_place import POPickPlace

TASKS: dict[str, type[Task]] = {cls.task_id: cls for cls in (PickCube, PickPlace, OpenCabinet, POPick, POPickPlace)}
TASK_ORDER = tuple(TASKS)
"""Index order of the ``task_id`` one-hot."""


def task_class(name: str) -> type[Task]:
    """The task registered under ``name``; raises ``ValueError`` listing the valid names."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(TASKS)}")
    return TASKS[name]


__all__ = ["SPLITS", "TASKS", "TASK_ORDER", "Expert", "Task", "TaskConfig", "task_class"]
