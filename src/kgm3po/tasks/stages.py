"""Task stages: the ordered milestones of a task (reach, grasp, lift, ...), read off ``Task.evaluate()``.

A task declares ``stages``, each a name and a test on the evaluation quantities; the last stage is the
task's success. ``stage_index`` is how far along the task a state is: 1 + the position of the furthest stage
whose test holds (0: none), so a later stage counts even where an earlier one's test no longer holds (the
TCP has left the cube it lifted). Evaluations report the share of episodes that reached each stage, and the
expert-start curriculum starts training episodes from the expert's first state at a drawn stage.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

REACH_TOLERANCE = 0.03
"""A TCP within this distance (m) of a point (cube centre, handle, knob) has reached it."""
LIFT_CLEARANCE = 0.02
"""A carried cube's bottom this far (m) above the table counts as lifted on the way to a place."""


@dataclass(frozen=True)
class Stage:
    """One milestone: ``reached(q)`` tests the quantities ``Task.evaluate()`` returned."""

    name: str
    reached: Callable[[Mapping[str, float]], bool]


def near(key: str, tolerance: float = REACH_TOLERANCE) -> Callable[[Mapping[str, float]], bool]:
    """The distance quantity ``key`` is within ``tolerance``."""
    return lambda q: q[key] <= tolerance


def flag(key: str) -> Callable[[Mapping[str, float]], bool]:
    """The indicator quantity ``key`` is set."""
    return lambda q: q[key] > 0.0


def after(gate: str, stages: Sequence[Stage]) -> tuple[Stage, ...]:
    """``stages`` whose tests also need the indicator ``gate`` (a cover cleared before the pick counts)."""
    return tuple(Stage(s.name, lambda q, test=s.reached: q[gate] > 0.0 and test(q)) for s in stages)


PICK = (Stage("reach", near("tcp_to_target")), Stage("grasp", flag("grasped")), Stage("lift", flag("success")))
"""The pick of pick-cube and po-pick: at the cube, holding it, lifted (success)."""
PLACE = (
    Stage("reach", near("tcp_to_target")),
    Stage("grasp", flag("grasped")),
    Stage("lift", lambda q: q["grasped"] > 0.0 and q["target_height"] >= LIFT_CLEARANCE),
    Stage("over_bin", lambda q: q["above_bin"] > 0.0 and q["target_height"] >= LIFT_CLEARANCE),
    Stage("in_bin", flag("success")),
)
"""The pick and place into the bin: carried over the footprint (held, or falling once released), in the bin."""
UNCOVER = (
    Stage("at_cover", lambda q: q["tcp_to_cover"] <= REACH_TOLERANCE or q["cover_grasped"] > 0.0),
    Stage("cleared", flag("cleared")),
)
"""Taking the target's cover off: the TCP at its knob (or holding the cover, which may sway in the grip as it
is carried), the cover moved clear."""


def stage_index(stages: Sequence[Stage], q: Mapping[str, float]) -> int:
    """1 + the position of the furthest stage reached in ``q`` (0: none)."""
    for k in range(len(stages), 0, -1):
        if stages[k - 1].reached(q):
            return k
    return 0


def staged_potential(stages: Sequence[Stage], q: Mapping[str, float], scale: float = 3.0) -> float:
    """``stage_index`` plus the closeness of the task's potential within it, ``1 - tanh(scale * -Phi)`` in
    (0, 1]: it rises at every stage reached, whatever the potential does there."""
    closeness = 1.0 - math.tanh(scale * max(0.0, -float(q["potential"])))
    return stage_index(stages, q) + closeness


def stage_shares(stages: Sequence[Stage], furthest: Sequence[int]) -> dict[str, float]:
    """Share of episodes whose furthest ``stage_index`` reached each stage, by stage name, in order."""
    n = max(len(furthest), 1)
    return {s.name: sum(k > i for k in furthest) / n for i, s in enumerate(stages)}
