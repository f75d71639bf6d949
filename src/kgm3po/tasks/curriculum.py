"""Curriculum as a manager of named terms that set parameters from the training step count.

The trainer calls ``env.set_progress(step)`` (``vector_env.call("set_progress", step)``); each term
computes a value from the step and writes it: a task-config field (e.g. a success tolerance), the
domain-randomisation range scale, or a reward weight.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kgm3po.settings import unknown

PRESETS = ("none", "default", "expert-starts", "cleared-starts", "cleared-spread-starts", "carry-starts")


def linear(step: int, start: float, end: float, steps: int, begin: int = 0) -> float:
    """``start`` until ``begin``, then linearly to ``end`` over ``steps`` steps."""
    frac = np.clip((step - begin) / max(steps, 1), 0.0, 1.0)
    return float(start + frac * (end - start))


@dataclass
class ExpertStarts:
    """The reset curriculum's setting in an env: the share of resets that start where the scripted expert
    reached a drawn stage (``ManipulationEnv._expert_start``)."""

    share: float = 0.0
    first_stage: str | None = None
    """The drawn stage is uniform from this one (by name) to all but the last; ``None``: from the first."""
    max_steps_factor: int = 2
    """The expert gets at most this many horizons to reach the drawn stage."""
    within_stage: int = 0
    """When the draw is the first stage of the range (``first_stage``): up to this many further expert steps
    inside it, drawn uniformly (0: its first step), so that those starts spread through the stage (on the cover
    tasks, past the expert letting go of the cover); an expert that leaves the stage sooner hands over at the
    next stage's first step. Later stages start at their first step (the last ones are short: spread, they
    would run into success)."""


@dataclass
class CurriculumTargets:
    """What curriculum terms may change."""

    task: Any
    rewards: Any
    events: Any
    resets: ExpertStarts = field(default_factory=ExpertStarts)


def task_param(t: CurriculumTargets, step: int, p: Mapping[str, Any]) -> float:
    """Set ``task.config.<field>`` (if the task has it) along a linear schedule."""
    value = linear(step, p["start"], p["end"], p["steps"], p.get("begin", 0))
    if hasattr(t.task.config, p["field"]):
        setattr(t.task.config, p["field"], value)
    return value


def randomisation_scale(t: CurriculumTargets, step: int, p: Mapping[str, Any]) -> float:
    """Widen the domain-randomisation ranges from ``start`` to ``end`` (fractions of the preset's)."""
    t.events.scale = linear(step, p["start"], p["end"], p["steps"], p.get("begin", 0))
    return t.events.scale


def reward_weight(t: CurriculumTargets, step: int, p: Mapping[str, Any]) -> float:
    """Move the weight of reward term ``term`` along a linear schedule."""
    value = linear(step, p["start"], p["end"], p["steps"], p.get("begin", 0))
    t.rewards.set_weight(p["term"], value)
    return value


def expert_start_share(t: CurriculumTargets, step: int, p: Mapping[str, Any]) -> float:
    """Move the share of resets that start from an expert's state along a linear schedule (``expert-starts``
    anneals it to 0, ``cleared-starts`` keeps it; evaluation always starts from the task's own resets), drawn
    from stage ``first_stage`` on where given, ``within_stage`` further steps into it at most."""
    first = p.get("first_stage")
    names = [s.name for s in t.task.stages]
    if first is not None and first not in names[:-1]:
        raise ValueError(
            f"expert starts from stage {first!r}: {t.task.task_id} has stages {', '.join(names)} "
            f"(allowed: any but the last, {names[-1]!r})"
        )
    t.resets.first_stage = first
    t.resets.within_stage = int(p.get("within_stage", 0))
    t.resets.share = linear(step, p["start"], p["end"], p["steps"], p.get("begin", 0))
    return t.resets.share


CurriculumFn = Callable[[CurriculumTargets, int, Mapping[str, Any]], float]


@dataclass(frozen=True)
class CurriculumTerm:
    name: str
    fn: CurriculumFn
    params: Mapping[str, Any] = field(default_factory=dict)


class CurriculumManager:
    def __init__(self, terms: list[CurriculumTerm], targets: CurriculumTargets) -> None:
        names = [t.name for t in terms]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate curriculum term names: {names}")
        self.terms, self.targets = terms, targets
        self.values: dict[str, float] = {}

    def update(self, step: int) -> dict[str, float]:
        if step < 0:
            raise ValueError(f"training step must be >= 0, got {step}")
        self.values = {t.name: t.fn(self.targets, step, t.params) for t in self.terms}
        return dict(self.values)


def default_terms() -> list[CurriculumTerm]:
    """Looser success early, randomisation ramped in, shaping faded (the ``default`` preset)."""
    return [
        CurriculumTerm(
            "lift_tolerance", task_param, {"field": "lift_height", "start": 0.03, "end": 0.05, "steps": 200_000}
        ),
        CurriculumTerm(
            "open_tolerance", task_param, {"field": "open_fraction", "start": 0.5, "end": 0.75, "steps": 200_000}
        ),
        CurriculumTerm("randomisation", randomisation_scale, {"start": 0.0, "end": 1.0, "steps": 300_000}),
        CurriculumTerm("shaping", reward_weight, {"term": "potential", "start": 5.0, "end": 2.0, "steps": 1_000_000}),
    ]


EXPERT_STARTS = CurriculumTerm("expert_starts", expert_start_share, {"start": 0.5, "end": 0.0, "steps": 300_000})
"""Half the training resets start from the expert's state at a drawn stage at first, none from 300k env steps
on (the ``expert-starts`` preset: ``default`` plus this term)."""


CLEARED_STARTS = CurriculumTerm(
    "expert_starts", expert_start_share, {"start": 0.2, "end": 0.2, "steps": 1, "first_stage": "cleared"}
)
"""A fifth of the training resets, all run long, start where the expert has cleared the target's cover or
later (the ``cleared-starts`` preset, for the cover tasks: ``default`` plus this term). The other four fifths
keep practising the uncovering from the task's own resets, which a half share early on crowded out."""


CLEARED_SPREAD_STARTS = CurriculumTerm(
    "expert_starts", expert_start_share, {**CLEARED_STARTS.params, "within_stage": 16}
)
"""``cleared-starts`` with the ``cleared`` starts spread up to 16 expert steps into that stage (the
``cleared-spread-starts`` preset). ``cleared`` starts at its first step with the expert holding the lifted
cover, a state the policy's own clearing (it pushes the cover off) never leaves; on shell-pick the expert
spends 13–17 steps in that stage, the later half of them with the cover let go and the hand on its way to the
cube."""


CARRY_STARTS = CurriculumTerm("expert_starts", expert_start_share, {**CLEARED_STARTS.params, "first_stage": "lift"})
"""A fifth of the training resets, all run long, start where the expert first lifted the cube or first held it
over the bin, about half each (the ``carry-starts`` preset, for the pick-and-place tasks: ``default`` plus this
term). Their policies carry the cube over the bin from their own resets and seldom let go there: these starts
practise the carry and the release from the states that own resets lead to."""


def preset_terms(preset: str) -> list[CurriculumTerm]:
    if preset not in PRESETS:
        raise unknown("curriculum preset", preset, PRESETS, "presets")
    if preset == "none":
        return []
    extra = {
        "expert-starts": [EXPERT_STARTS],
        "cleared-starts": [CLEARED_STARTS],
        "cleared-spread-starts": [CLEARED_SPREAD_STARTS],
        "carry-starts": [CARRY_STARTS],
    }.get(preset, [])
    return default_terms() + extra


def without_pinned(terms: list[CurriculumTerm], pinned: Collection[str]) -> list[CurriculumTerm]:
    """The terms less the reward-weight schedules of the ``pinned`` reward terms: an explicit weight pins its
    term, and a schedule would overwrite it at every progress update."""
    return [t for t in terms if t.fn is not reward_weight or t.params["term"] not in pinned]


def describe(terms: list[CurriculumTerm]) -> list[dict[str, Any]]:
    """The terms as JSON-ready records (the function by name)."""
    return [{"name": t.name, "fn": t.fn.__name__, "params": dict(t.params)} for t in terms]
