"""Reward terms of the general formula, as named records (function, weight, parameters).

    r = a_succ 1[success] + g_Phi (Phi(s') - Phi(s)) + beta . dpsi - l_a |a_arm|^2 - l_j |q' - q|^2
        - l_c 1[collision] - l_t   (+ w_p proximity(Phi(s')) + w_h 1[grasped(s')] + w_s staged(s')
        + w_m beta . d(max psi so far) + w_f 1[failure(s')] + w_r 1[release_ready(s)] (1 - a_grip) / 2,
        weights 0 in the task, set for training)

Each term is a ``RewardTerm``; its function reads the quantities ``Task.evaluate()`` returned before and
after the step (plus the action and joint positions). Signed weights live in config, so a task or a
curriculum changes a weight without touching code, and every weighted term is reported in ``info``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from kgm3po.sim.controller import GRIPPER, MOTION


@dataclass(frozen=True)
class RewardContext:
    """What a reward term may read."""

    prev: Mapping[str, float]
    cur: Mapping[str, float]
    action: np.ndarray
    q_prev: np.ndarray
    q_cur: np.ndarray


TermFn = Callable[[RewardContext, Mapping[str, float]], float]


def success(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """1 when the task is solved after the step."""
    return float(ctx.cur["success"])


def potential(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """Change of the staged potential Phi (potential-based shaping)."""
    return float(ctx.cur["potential"] - ctx.prev["potential"])


def proximity(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """``1 - tanh(scale * -Phi(s'))`` in (0, 1]: how close the staged potential is to its goal, paid every step.

    Why a level term next to the potential difference: a potential difference cancels out of the advantage
    once the critic can compute Phi (Ng et al. 1999 — the advantages are exactly those of the unshaped task),
    which a critic that reads the scene graph or the privileged state soon can; what is left is the sparse
    success and the penalties, whose optimum is to hold still. This term is not a difference, so it stays in
    the advantage. Off in the task's formula (weight 0, so evaluation returns and calibration are unchanged);
    the trainer's training envs weight it (``TrainConfig.reward_weights``). Keep ``weight / (1 - gamma)`` below
    the success reward, or hovering next to the goal forever (time limits bootstrap) would beat succeeding.
    """
    return float(1.0 - np.tanh(params["scale"] * max(0.0, -float(ctx.cur["potential"]))))


def holding(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """1 while the task's grasp indicator (``grasped``: the target, or the drawer handle) is set after the step.

    A level for the same reason as ``proximity``: the ``grasped`` event increment is a difference, so it too
    cancels out of an informed critic's advantage, and the staged potential does not change when a grasp
    starts (before lifting, ``target_to_goal`` is the full lift height either way). Without a per-step value
    for holding, a grasp is worth nothing until the lift completes. ManiSkill's dense PickCube reward has the
    same ``is_grasped`` level. Weight 0 in the task; the trainer weights it like ``proximity``
    (``kgm3po.train.trainer.training_reward_weights``). Keep ``(w_proximity + W) / (1 - gamma)`` below the
    success reward, or holding forever beats lifting.
    """
    return float(ctx.cur.get("grasped", 0.0))


def staged(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """How far along the task's stages the state is, in [0, 1]: ``staged_potential / (stages + 1)``, paid every
    step (``kgm3po.tasks.stages``). A level that rises at every stage reached (a grasp included, where the
    task's potential stays flat) and, within a stage, with ``proximity``'s closeness of the potential: the
    staged dense reward of ManiSkill's tasks (reach, grasped, placed while grasped) in one term. Weight 0 in
    the task; a training run weights it with ``--reward-weight staged=W``, under the same bound as
    ``proximity``."""
    return float(ctx.cur.get("staged_potential", 0.0) / (ctx.cur.get("stages", 0.0) + 1.0))


def release(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """``(1 - g) / 2`` for the gripper command ``g`` (-1 open ... +1 closed) given while the task's target was held
    where it is to be let go (``release_ready`` before the step: over the bin), else 0.

    Why: the command holds a 4 cm cube anywhere in about [0, 1] and lets go only below about -0.05, so a
    Gaussian policy holding at +0.8 with std 0.3 samples a release about once in five hundred steps, and no
    sample short of the threshold changes the outcome: the policy gets no gradient toward the release
    (BENCHMARKS.md, "Why the release is not explored"). This term slopes that flat stretch, the action-side
    counterpart of ManiSkill's ungrasp reward. Weight 0 in the task; a training run weights it with
    ``--reward-weight release=W``, within the same bound as the levels (at 0.5 it did not move the gripper:
    "Lever 9")."""
    return float(ctx.prev.get("release_ready", 0.0)) * (1.0 - float(ctx.action[GRIPPER])) * 0.5


def events(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """beta . dpsi: weighted increments of event indicators (params map event name -> beta)."""
    return float(sum(beta * (float(ctx.cur[k]) - float(ctx.prev[k])) for k, beta in params.items()))


def milestones(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """The events' increments, each paid once per episode: ``beta`` times the rise of the episode's best value
    of the event (``ever_<name>``, kept by the env), so a grasp pays when it first happens and letting go,
    which a place or an uncover needs, takes nothing back. Weight 0 in the task; ``--shaping milestones``
    weighs it in place of ``events``, whose increments fall back at every release."""
    best = [(ctx.cur.get(f"ever_{k}", 0.0), ctx.prev.get(f"ever_{k}", 0.0), beta) for k, beta in params.items()]
    return float(sum(beta * (float(now) - float(before)) for now, before, beta in best))


def action_l2(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """|a_arm|^2: the squared TCP motion command, the last (gripper) entry left out.

    The gripper entry is an absolute command (-1 open ... +1 closed), not an effort: penalising its square
    pays the policy to keep the gripper half closed, too narrow for a 4 cm cube (BENCHMARKS.md)."""
    arm = ctx.action[MOTION]
    return float(np.dot(arm, arm))


def joint_motion_l2(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """|q' - q|^2 over the arm joints."""
    d = ctx.q_cur - ctx.q_prev
    return float(np.dot(d, d))


def collision(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """1 when the arm touches the table, a wall or a cabinet body."""
    return float(ctx.cur["collision"])


def failure(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """1 on the step the task fails (a cube off the table): the episode ends there.

    Weight 0 in the task. A training reward whose per-step levels are negative (``time`` weighted to cancel
    ``proximity`` and ``holding``, so that hovering costs and only success ends the cost) would otherwise make
    failing, which also ends the episode, worth more than trying; weight it at about the discounted cost of
    the rest of an episode, e.g. ``--reward-weight failure=-10``."""
    return float(ctx.cur.get("failure", 0.0))


def time_penalty(ctx: RewardContext, params: Mapping[str, float]) -> float:
    """A constant 1 per step."""
    return 1.0


@dataclass(frozen=True)
class RewardTerm:
    """One named term: ``weight * fn(ctx, params)``."""

    name: str
    fn: TermFn
    weight: float
    params: Mapping[str, float] = field(default_factory=dict)


def default_terms(events_beta: Mapping[str, float], success_weight: float = 10.0) -> list[RewardTerm]:
    """The general formula with this project's default weights (events differ per task)."""
    return [
        RewardTerm("success", success, success_weight),
        RewardTerm("potential", potential, 5.0),
        RewardTerm("proximity", proximity, 0.0, {"scale": 3.0}),
        RewardTerm("holding", holding, 0.0),
        RewardTerm("staged", staged, 0.0),
        RewardTerm("events", events, 1.0, dict(events_beta)),
        RewardTerm("milestones", milestones, 0.0, dict(events_beta)),
        RewardTerm("release", release, 0.0),
        RewardTerm("action", action_l2, -0.01),
        RewardTerm("joint_motion", joint_motion_l2, -0.01),
        RewardTerm("collision", collision, -0.5),
        RewardTerm("failure", failure, 0.0),
        RewardTerm("time", time_penalty, -0.01),
    ]


class RewardManager:
    """Evaluates the terms; weights can be changed at run time (curriculum)."""

    def __init__(self, terms: list[RewardTerm]) -> None:
        names = [t.name for t in terms]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate reward term names: {names}")
        self.terms = {t.name: t for t in terms}

    def set_weight(self, name: str, weight: float) -> None:
        if name not in self.terms:
            raise ValueError(f"unknown reward term {name!r}; terms: {', '.join(self.terms)}")
        t = self.terms[name]
        self.terms[name] = RewardTerm(t.name, t.fn, float(weight), t.params)

    def compute(self, ctx: RewardContext) -> tuple[float, dict[str, float]]:
        """Total reward and each weighted term."""
        parts = {name: t.weight * t.fn(ctx, t.params) for name, t in self.terms.items()}
        return float(sum(parts.values())), parts
