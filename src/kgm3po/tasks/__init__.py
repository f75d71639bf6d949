"""Tasks: objects, randomisation, success, reward terms and scripted experts (docs/architecture.md §3)."""

from __future__ import annotations

from kgm3po.settings import unknown
from kgm3po.tasks import open_cabinet, pick_cube, pick_place, po_pick, po_pick_place, shell_pick  # noqa: F401
from kgm3po.tasks.base import SPLITS, Expert, Task, TaskConfig, check_split
from kgm3po.tasks.base import TASKS as _REGISTERED

TASKS: dict[str, type[Task]] = dict(sorted(_REGISTERED.items(), key=lambda item: item[1].task_index))
"""Every task by id, in one-hot order. Each task registers itself where it is defined (it sets ``task_id``
and ``task_index``); importing its module here is what makes it known."""
TASK_ORDER = tuple(TASKS)
"""Index order of the ``task_id`` one-hot."""


def task_class(name: str) -> type[Task]:
    """The task registered under ``name``; raises ``ValueError`` listing the valid names."""
    if name not in TASKS:
        raise unknown("task", name, TASKS)
    return TASKS[name]


__all__ = ["SPLITS", "TASKS", "TASK_ORDER", "Expert", "Task", "TaskConfig", "check_split", "task_class"]
