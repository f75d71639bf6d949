"""Task stages: along scripted-expert episodes the stage never goes back, passes every stage and ends at the last
(success), and the staged potential rises at each stage change (the task's own potential stays flat at a grasp);
the expert-start curriculum hands over at a drawn stage; evaluations report the share of episodes per stage."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from kgm3po.envs import make_env
from kgm3po.eval.rollouts import play
from kgm3po.tasks import TASK_ORDER
from kgm3po.tasks.curriculum import preset_terms
from kgm3po.tasks.stages import stage_shares

SEEDS = range(6)


@pytest.mark.parametrize("task", TASK_ORDER)
def test_expert_stages_never_go_back_and_end_at_success(task: str):
    env = make_env(task, "franka", obs_mode="state")
    last = len(env.task.stages)
    solved = 0
    for seed in SEEDS:
        _, info = env.reset(seed=seed)
        expert = env.task.expert()
        stages, staged = [info["privileged"]["stage"]], [info["privileged"]["staged_potential"]]
        done = False
        while not done:
            _, _, term, trunc, info = env.step(expert.act(env.sim, env.task))
            stages.append(info["privileged"]["stage"])
            staged.append(info["privileged"]["staged_potential"])
            done = term or trunc
        if not info["success"]:
            continue
        solved += 1
        assert all(b >= a for a, b in itertools.pairwise(stages)), (seed, stages)
        assert stages[0] == 0 and stages[-1] == last, (seed, stages)
        assert set(range(last + 1)) <= set(stages), (seed, stages)  # every stage on the way, none skipped
        rises = [b > a for a, b, k, k2 in zip(staged, staged[1:], stages, stages[1:], strict=False) if k2 > k]
        assert all(rises), (seed, staged)  # the staged potential rises at every stage change
    assert solved >= len(SEEDS) - 1


@pytest.mark.parametrize("task", ["pick-place", "shell-pick"])
def test_expert_starts_hand_over_before_the_last_stage(task: str):
    env = make_env(task, "franka", obs_mode="state")
    env.expert_starts.share = 1.0
    start = [int(env.reset(seed=s)[1]["privileged"]["stage"]) for s in range(8)]
    assert all(s < len(env.task.stages) for s in start) and np.mean([s >= 1 for s in start]) >= 0.75, start
    assert len(set(start)) >= 2  # the stage is drawn


def test_cleared_starts_hand_over_past_the_cover_and_refuse_a_task_without_one():
    env = make_env("shell-pick", "franka", obs_mode="state", curriculum="cleared-starts")
    env.set_progress(400_000)  # kept all run long
    assert env.expert_starts.share == pytest.approx(0.2) and env.expert_starts.first_stage == "cleared"
    env.expert_starts.share = 1.0
    cleared = 1 + [s.name for s in env.task.stages].index("cleared")
    start = [int(env.reset(seed=s)[1]["privileged"]["stage"]) for s in range(6)]
    handed = [s for s in start if s >= cleared]
    assert len(handed) >= 4 and all(s < len(env.task.stages) for s in start), start
    with pytest.raises(ValueError, match="pick-cube has stages reach, grasp, lift"):
        make_env("pick-cube", "franka", obs_mode="state", curriculum="cleared-starts").set_progress(0)


def test_spread_starts_begin_inside_the_stage_past_the_expert_letting_go_of_the_cover():
    """``cleared`` starts begin with the expert holding the lifted cover; spread through the stage, some begin
    after it let go."""
    cleared = 2  # stage index: at_cover, then cleared

    def starts(preset: str) -> list[tuple[int, bool]]:
        env = make_env("shell-pick", "franka", obs_mode="state", curriculum=preset)
        env.set_progress(0)
        env.expert_starts.share = 1.0
        out = []
        for seed in range(12):
            q = env.reset(seed=seed)[1]["privileged"]
            out.append((int(q["stage"]), bool(q["cover_grasped"])))
        return out

    first, spread = starts("cleared-starts"), starts("cleared-spread-starts")
    assert all(held for stage, held in first if stage == cleared), first
    assert any(not held for stage, held in spread if stage == cleared), spread
    assert sum(stage >= cleared for stage, _ in spread) >= 8, spread  # the rest: the expert failed, own reset


def test_carry_starts_begin_with_the_cube_held_lifted_or_over_the_bin():
    env = make_env("pick-place", "franka", obs_mode="state", curriculum="carry-starts")
    env.set_progress(400_000)  # kept all run long
    assert env.expert_starts.share == pytest.approx(0.2) and env.expert_starts.first_stage == "lift"
    env.expert_starts.share = 1.0
    starts = []
    for seed in range(10):
        q = env.reset(seed=seed)[1]["privileged"]
        starts.append((int(q["stage"]), bool(q["grasped"]), bool(q["above_bin"])))
    lift, over_bin = 3, 4  # stages reached: reach, grasp, lift (, over_bin)
    assert all(held for _, held, _ in starts) and {s for s, _, _ in starts} == {lift, over_bin}, starts
    assert all(above for s, _, above in starts if s == over_bin), starts


def test_without_expert_starts_resets_are_unchanged():
    plain, curriculum = (
        make_env("pick-place", "franka", obs_mode="state", curriculum=c) for c in ("none", "expert-starts")
    )
    curriculum.set_progress(10_000_000)  # annealed to 0
    assert curriculum.expert_starts.share == 0.0
    for seed in (0, 1):
        a, b = plain.reset(seed=seed)[0], curriculum.reset(seed=seed)[0]
        np.testing.assert_array_equal(a["state"], b["state"])
    curriculum.set_progress(0)
    assert curriculum.expert_starts.share == pytest.approx(0.5)
    assert "expert_starts" in {t.name for t in preset_terms("expert-starts")}


def test_evaluation_stage_shares():
    env = make_env("pick-cube", "franka", obs_mode="state")
    expert = env.task.expert()
    stats = play(env, lambda obs: expert.act(env.sim, env.task), [0, 1], on_reset=expert.reset)
    assert stats.stages == [3, 3] and stats.failures == [False, False]
    assert stage_shares(env.task.stages, [3, 1, 0, 2]) == {"reach": 0.75, "grasp": 0.5, "lift": 0.25}


def test_evaluation_counts_an_episode_ended_by_failure():
    env = make_env("pick-cube", "franka", obs_mode="state")
    task = env.task

    def knock_a_cube_off(obs):  # the first step finds a cube under the table top: the task's failure
        task.set_free_pose(env.sim, task.cube_bodies[1], np.array([0.5, 0.0, -0.3]), 0.0)
        return np.zeros(7)

    stats = play(env, knock_a_cube_off, [0])
    assert stats.failures == [True] and stats.successes == [False] and stats.lengths == [1]
