"""The grid's frozen training settings: what every ``cpu``-budget run trains at, and when they were fixed.

The trainer records in each run's ``settings.json`` the date and the settings a run departs from; the report
keeps runs that depart apart from the main table.
"""

from __future__ import annotations

from typing import Any

FROZEN_AGENTS = ("m3po", "kg-m3po")
"""The agents the frozen settings were measured for (the baselines keep their own defaults)."""

FROZEN_ON = "2026-12-20"
"""When ``FROZEN`` was frozen (every run's ``settings.json`` records it, and the settings the run departs from)."""
FROZEN: dict[str, Any] = {
    "curriculum": "default",
    "shaping": "levels",
    "reward_weights": {},
    "agent_config": {},
    "kg": {},
}
"""The grid's training settings beyond each agent's own defaults (``kgm3po train`` options; the ``cpu`` budget
runs at them): runs made with others are reported apart (``report.build.run_variant``). The levers measured
against them on seed 0 (expert-start resets and staged shaping on pick-place, milestones shaping, γ 0.95 and
expert-start resets on the two cover tasks) did no better, so the trainer's defaults are the best found
(BENCHMARKS.md, "Where runs get stuck")."""
FROZEN_BY_TASK: dict[str, dict[str, Any]] = {}
"""Agent settings frozen for one task beyond ``FROZEN`` (M3PO and KG-M3PO; the grid passes them as ``--set``):
task -> ``agent_config`` overrides. Empty: every task trains at ``FROZEN``."""


def frozen_for(agent: str, task: str) -> dict[str, Any]:
    """The frozen settings of one (agent, task) cell: ``FROZEN`` with that task's ``FROZEN_BY_TASK`` agent
    settings for the M3PO agents (``task="all"``, a multi-task run: ``FROZEN``)."""
    extra = FROZEN_BY_TASK.get(task, {}) if agent in FROZEN_AGENTS else {}
    return {**FROZEN, "agent_config": {**FROZEN["agent_config"], **extra}}
