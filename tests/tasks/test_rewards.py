"""Reward terms are named records whose weights can be changed at run time."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from kgm3po.envs import make_env
from kgm3po.tasks.rewards import RewardContext, RewardManager, default_terms, failure, holding


def _ctx(**cur):
    base = {"success": 0.0, "potential": -0.3, "grasped": 0.0, "lifted": 0.0, "collision": 0.0}
    return RewardContext(
        prev=base, cur={**base, **cur}, action=np.ones(7) * 0.5, q_prev=np.zeros(7), q_cur=np.full(7, 0.1)
    )


def test_terms_follow_the_general_formula():
    mgr = RewardManager(default_terms({"grasped": 2.0, "lifted": 1.0}))
    total, parts = mgr.compute(_ctx(success=1.0, potential=-0.1, grasped=1.0, collision=1.0))
    w = {n: t.weight for n, t in mgr.terms.items()}
    assert parts["success"] == w["success"]
    assert parts["potential"] == pytest.approx(w["potential"] * 0.2)
    assert parts["events"] == pytest.approx(2.0)
    assert parts["action"] == pytest.approx(w["action"] * 6 * 0.25)  # the gripper command is not an effort
    assert parts["joint_motion"] == pytest.approx(w["joint_motion"] * 7 * 0.01)
    assert parts["collision"] == w["collision"] < 0
    assert total == pytest.approx(sum(parts.values()))


def test_weights_are_configurable():
    mgr = RewardManager(default_terms({}))
    mgr.set_weight("success", 100.0)
    _, parts = mgr.compute(_ctx(success=1.0))
    assert parts["success"] == 100.0
    with pytest.raises(ValueError, match="unknown reward term"):
        mgr.set_weight("style", 1.0)


def test_proximity_is_off_in_the_task_and_a_bounded_level_when_weighted():
    mgr = RewardManager(default_terms({}))
    assert mgr.terms["proximity"].weight == 0.0  # the task's formula (evaluation, calibration) is unchanged
    mgr.set_weight("proximity", 0.05)
    levels = [mgr.compute(_ctx(potential=p))[1]["proximity"] / 0.05 for p in (-0.6, -0.3, -0.1, 0.0)]
    assert levels[-1] == pytest.approx(1.0) and all(0 < a < b for a, b in itertools.pairwise(levels))
    # a level, not a difference: paid again when nothing changes
    same = RewardContext(prev=_ctx().cur, cur=_ctx().cur, action=np.zeros(7), q_prev=np.zeros(7), q_cur=np.zeros(7))
    assert mgr.compute(same)[1]["proximity"] == pytest.approx(0.05 * levels[1])
    assert mgr.terms["success"].weight > 0.05 / (1 - 0.99)  # hovering forever stays below succeeding


def test_holding_is_off_in_the_task_and_paid_every_step_a_grasp_lasts():
    mgr = RewardManager(default_terms({"grasped": 1.0}))
    assert mgr.terms["holding"].weight == 0.0
    mgr.set_weight("holding", 0.1)
    assert mgr.compute(_ctx())[1]["holding"] == 0.0
    gained = mgr.compute(_ctx(grasped=1.0))[1]
    assert gained["holding"] == pytest.approx(0.1) and gained["events"] == pytest.approx(1.0)
    held = {**_ctx().cur, "grasped": 1.0}
    still = RewardContext(prev=held, cur=held, action=np.zeros(7), q_prev=np.zeros(7), q_cur=np.zeros(7))
    parts = mgr.compute(still)[1]
    assert parts["holding"] == pytest.approx(0.1) and parts["events"] == 0.0  # the level stays, the increment not
    no_grasp = RewardContext(prev={}, cur={}, action=np.zeros(7), q_prev=np.zeros(7), q_cur=np.zeros(7))
    assert holding(no_grasp, {}) == 0.0  # a task without a grasp indicator


def test_failure_is_off_in_the_task_and_paid_once_when_weighted():
    mgr = RewardManager(default_terms({}))
    assert mgr.terms["failure"].weight == 0.0
    mgr.set_weight("failure", -10.0)
    assert mgr.compute(_ctx())[1]["failure"] == 0.0
    assert mgr.compute(_ctx(failure=1.0))[1]["failure"] == pytest.approx(-10.0)
    assert failure(RewardContext(prev={}, cur={}, action=np.zeros(7), q_prev=np.zeros(7), q_cur=np.zeros(7)), {}) == 0


def test_milestones_pay_each_event_once_per_episode_and_take_nothing_back_at_a_release():
    """Along the pick-place expert the ``events`` increments sum to 0 (the grasp and the carry over the bin
    both end at the release); the ``milestones`` pay each event's beta once and are never negative."""
    env = make_env("pick-place", "franka", obs_mode="state", reward_weights={"milestones": 1.0})
    beta = env.rewards.terms["events"].params
    assert env.rewards.terms["milestones"].params == beta and set(beta) == {"grasped", "over_bin"}
    solved = 0
    for seed in range(3):
        env.reset(seed=seed)
        expert, done, paid, events = env.task.expert(), False, [], []
        while not done:
            _, _, term, trunc, info = env.step(expert.act(env.sim, env.task))
            paid.append(info["reward_terms"]["milestones"])
            events.append(info["reward_terms"]["events"])
            done = term or trunc
        if not info["success"]:
            continue
        solved += 1
        assert min(paid) >= 0.0 and sum(paid) == pytest.approx(sum(beta.values()))
        assert min(events) < 0.0 and sum(events) == pytest.approx(0.0)  # given at the grasp, taken at the release
    assert solved >= 2
    assert RewardManager(default_terms({"grasped": 1.0})).terms["milestones"].weight == 0.0  # off in the task


def test_release_is_off_in_the_task_and_pays_for_opening_only_where_the_cube_is_ready_to_let_go():
    mgr = RewardManager(default_terms({}))
    assert mgr.terms["release"].weight == 0.0
    mgr.set_weight("release", 0.5)
    ready = {**_ctx().cur, "release_ready": 1.0}

    def paid(prev: dict, grip: float) -> float:
        action = np.zeros(7)
        action[-1] = grip
        ctx = RewardContext(prev=prev, cur=_ctx().cur, action=action, q_prev=np.zeros(7), q_cur=np.zeros(7))
        return mgr.compute(ctx)[1]["release"]

    assert [paid(ready, g) for g in (1.0, 0.0, -1.0)] == pytest.approx([0.0, 0.25, 0.5])  # a slope to the release
    assert paid(_ctx().cur, -1.0) == 0.0  # opening anywhere else earns nothing


def test_the_cube_held_over_the_bin_is_ready_to_let_go():
    env = make_env("pick-place", "franka", obs_mode="state")
    env.expert_starts.share, env.expert_starts.first_stage = 1.0, "over_bin"
    _, info = env.reset(seed=3)
    assert info["privileged"]["over_bin"] == info["privileged"]["release_ready"] == 1.0
    env.expert_starts.share = 0.0
    _, info = env.reset(seed=3)
    assert info["privileged"]["release_ready"] == 0.0
