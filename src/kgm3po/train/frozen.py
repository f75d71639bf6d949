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
against them on seed 0 (expert-start resets, staged shaping, resets carrying the cube and the release slope on
pick-place, milestones shaping, γ 0.95 and expert-start resets on the two cover tasks, a fifth of the resets past
the cover at γ 0.95 on shell-pick; a floor, a per-state spread and a bounded mean for the policy's gripper on
pick-place) did no better, so the trainer's defaults are the best found there; the early ones on the cover tasks
ran on their first revision, whose clear test paid for pushing the cube along (BENCHMARKS.md, "Where runs get
stuck"). What did better on one task is frozen for it in ``FROZEN_BY_TASK``."""
FROZEN_BY_TASK: dict[str, dict[str, Any]] = {
    "pick-place": {"agent_config": {"demo_episodes": 100, "demo_coef": 0.5, "demo_batch": 32}},
    "po-pick-place": {"agent_config": {"consistency_coef": 2.0}},
}
"""Settings frozen for one task beyond ``FROZEN`` (M3PO and KG-M3PO; the grid passes them as ``--curriculum``,
``--set`` and ``--reward-weight``): task -> a partial ``FROZEN`` of ``TASK_KEYS`` (a curriculum preset,
``agent_config`` overrides, training reward weights on top of the shaping's). po-pick-place trains its world
model at a tenth of the consistency weight: at the default both agents' latents collapsed to one state and the
policy to one action, and at 2 the latent stays spread and the cover comes off. pick-place learns from 100
scripted-expert episodes beside its policy gradient (``M3POConfig.demo_coef``): the policy that never let go of
the cube over the bin lets go there, and success rose from 0.06 to 0.46 (BENCHMARKS.md, "Where runs get stuck",
lever 14)."""
FROZEN_BY_TASK_ON: dict[str, str] = {"pick-place": "2026-12-25", "po-pick-place": "2026-12-25"}
"""When each task's ``FROZEN_BY_TASK`` entry was frozen (``settings.json`` records it beside ``FROZEN_ON``)."""
TASK_KEYS = ("curriculum", "agent_config", "reward_weights")
"""What ``FROZEN_BY_TASK`` may set for a task."""


def frozen_by_task(agent: str, task: str) -> dict[str, Any]:
    """The settings frozen for this (agent, task) cell beyond ``FROZEN`` (``{}``: none; the baselines, and
    ``task="all"``, a multi-task run, have none)."""
    extra = FROZEN_BY_TASK.get(task, {}) if agent in FROZEN_AGENTS else {}
    wrong = sorted(set(extra) - set(TASK_KEYS))
    if wrong:
        raise ValueError(f"FROZEN_BY_TASK[{task!r}] sets {', '.join(wrong)}; allowed: {', '.join(TASK_KEYS)}")
    return extra


def frozen_for(agent: str, task: str) -> dict[str, Any]:
    """The frozen settings of one (agent, task) cell: ``FROZEN`` with that task's ``FROZEN_BY_TASK``."""
    extra = frozen_by_task(agent, task)
    merged = {k: {**FROZEN[k], **extra.get(k, {})} for k in ("agent_config", "reward_weights")}
    return {**FROZEN, **extra, **merged}
