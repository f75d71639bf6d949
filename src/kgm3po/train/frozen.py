"""The grid's frozen training settings: what every ``cpu``-budget run trains at, and when they were fixed.

The trainer records in each run's ``settings.json`` the date and the settings a run departs from; the report
keeps runs that depart apart from the main table.
"""

from __future__ import annotations

from typing import Any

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
runs at them): runs made with others are reported apart (``report.build.run_variant``). The two levers measured
against them on pick-place, seed 0 (expert-start resets, staged shaping) did worse, so the trainer's defaults
are the best found (BENCHMARKS.md, "Where runs get stuck")."""
