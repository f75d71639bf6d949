"""Which revision of each task a run trained on, and whether the task has been revised since.

A task's ``revision`` rises when its reward, success or stage tests change meaning. The trainer records the
revisions in ``settings.json``; a finished run of an older revision is ``outdated``: the grid runs its cell
again (``reproduce.grid``) and the report keeps it out of the main table (``report.build``).
"""

from __future__ import annotations

import json
from pathlib import Path

from kgm3po.tasks import TASK_ORDER, task_class

SETTINGS_KEY = "task_revisions"
"""Where ``settings.json`` records them; a run written before it existed trained on revision 1."""


def task_revisions(tasks: list[str]) -> dict[str, int]:
    """The current revision of each task."""
    return {t: task_class(t).revision for t in tasks}


def recorded_revisions(run_dir: Path) -> dict[str, int]:
    """The revisions a run trained on, by task (``{}``: no readable ``config.json``)."""
    try:
        cfg = json.loads((run_dir / "config.json").read_text())
    except (OSError, ValueError):
        return {}
    tasks = list(TASK_ORDER) if cfg.get("task") == "all" else [cfg.get("task", "")]
    try:
        recorded = json.loads((run_dir / "settings.json").read_text()).get(SETTINGS_KEY, {})
    except (OSError, ValueError):
        recorded = {}
    return {t: int(recorded.get(t, 1)) for t in tasks if t in TASK_ORDER}


def outdated(run_dir: Path) -> dict[str, tuple[int, int]]:
    """The tasks revised since the run trained: task -> (the run's revision, the current one)."""
    recorded = recorded_revisions(run_dir)
    now = task_revisions(list(recorded))
    return {t: (r, now[t]) for t, r in recorded.items() if r < now[t]}


def outdated_label(run_dir: Path) -> str:
    """What an outdated run trained on, e.g. ``task shell-pick r1 (now r2)`` (empty: up to date)."""
    return ", ".join(f"task {t} r{old} (now r{new})" for t, (old, new) in sorted(outdated(run_dir).items()))
