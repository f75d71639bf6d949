"""All six tasks on both robots: solvable by the expert, not by chance, documented, split-aware."""

from __future__ import annotations

import numpy as np
import pytest

from kgm3po.envs import make_env
from kgm3po.eval.rollouts import run_episodes
from kgm3po.tasks import TASKS, task_class
from kgm3po.tasks.palette import NOVEL_COLOURS, TRAIN_COLOURS

EXPERT_BAR = {
    "pick-cube": 0.9,
    "pick-place": 0.9,
    "open-cabinet": 0.9,
    "po-pick": 0.9,
    "po-pick-place": 0.8,
    "shell-pick": 0.9,
}
PAIRS = [(t, r) for t in TASKS for r in ("franka", "ur5e")]


def test_six_tasks_registered():
    assert list(TASKS) == list(EXPERT_BAR)
    assert {task_class(t).horizon for t in TASKS} == {24, 40, 48}
    assert task_class("po-pick-place").horizon == 48 and task_class("shell-pick").horizon == 40


@pytest.mark.parametrize("task,robot", PAIRS)
def test_expert_solves_100_seeds_with_default_randomisation(task, robot):
    s = run_episodes(task, robot, "expert", 100, seed=0)  # envs default to randomisation="default"
    assert s.success_rate >= EXPERT_BAR[task], s.success_rate
    assert s.mean_length <= task_class(task).horizon


@pytest.mark.parametrize("task,robot", PAIRS)
def test_random_policy_rarely_succeeds(task, robot):
    s = run_episodes(task, robot, "random", 100, seed=0)
    assert s.success_rate <= 0.05, s.success_rate


@pytest.mark.parametrize("task", list(TASKS))
def test_docstring_and_goal_strings(task):
    cls = task_class(task)
    for section in ("Task:", "Randomisation:", "Success:"):
        assert section in cls.__doc__
    assert len(cls.goal_strings()) >= 3


@pytest.mark.parametrize("task", ["pick-cube", "pick-place", "po-pick", "po-pick-place", "shell-pick"])
def test_goal_names_the_target_colour(task):
    env = make_env(task, "franka", obs_mode="state")
    for seed in range(5):
        _, info = env.reset(seed=seed)
        assert env.task.colours[env.task.target] in info["goal"]


@pytest.mark.parametrize("task", ["pick-cube", "pick-place", "po-pick", "po-pick-place", "shell-pick"])
def test_novel_split_uses_held_out_colours_sizes_and_layouts(task):
    train = make_env(task, "ur5e", obs_mode="state", split="train")
    novel = make_env(task, "ur5e", obs_mode="state", split="novel")
    assert novel.task.config.half > train.task.config.half
    lo, hi = np.array(train.task.config.region_low), np.array(train.task.config.region_high)
    outside = 0
    for seed in range(30):
        train.reset(seed=seed)
        novel.reset(seed=seed)
        assert set(train.task.colours) <= set(TRAIN_COLOURS)
        assert set(novel.task.colours) <= set(NOVEL_COLOURS)
        xy_train = train.sim.data.xpos[train.task.target_body][:2]
        xy_novel = novel.sim.data.xpos[novel.task.target_body][:2]
        if task == "po-pick":  # behind the wall: held out by lateral position
            assert abs(xy_train[1]) <= 0.14 <= abs(xy_novel[1])
            continue
        if task not in ("po-pick-place", "shell-pick"):  # (their layout regions are wider than the train box)
            assert np.all(xy_train >= lo) and np.all(xy_train <= hi)
        outside += int(np.any(xy_novel < lo) or np.any(xy_novel > hi))
    if task != "po-pick":
        assert outside == 30


def test_novel_cabinet_poses_are_held_out():
    train = make_env("open-cabinet", "franka", obs_mode="state", split="train")
    novel = make_env("open-cabinet", "franka", obs_mode="state", split="novel")
    for seed in range(20):
        train.reset(seed=seed)
        novel.reset(seed=seed)
        assert abs(train.task.yaw) <= 0.3 < abs(novel.task.yaw)


def test_unknown_split():
    with pytest.raises(ValueError, match="valid splits: train, novel"):
        make_env("pick-cube", "franka", split="test")


@pytest.mark.parametrize("task", ["po-pick", "po-pick-place", "shell-pick"])
@pytest.mark.parametrize("robot", ["franka", "ur5e"])
def test_target_hidden_in_initial_wrist_view(task, robot):
    env = make_env(task, robot, obs_mode="state")
    hidden = 0
    for seed in range(100):
        env.reset(seed=seed)
        seg = env.sim.render("wrist", rgb=False, segmentation=True).segmentation
        target = env.sim.scene.instance_id(env.task.cube_names[env.task.target])
        hidden += int(not np.any(seg == target))
    assert hidden >= 95, hidden


def test_fully_observable_targets_are_visible():
    env = make_env("pick-cube", "franka", obs_mode="state")
    seen = 0
    for seed in range(20):
        env.reset(seed=seed)
        seg = env.sim.render("wrist", rgb=False, segmentation=True).segmentation
        seen += int(np.any(seg == env.sim.scene.instance_id(env.task.cube_names[env.task.target])))
    assert seen >= 18


@pytest.mark.parametrize("task", ["po-pick-place", "shell-pick"])
def test_a_cover_pushed_along_with_its_cube_clears_nothing(task):
    env = make_env(task, "franka", obs_mode="state", randomisation="none")
    env.reset(seed=0)
    sim, t = env.sim, env.task
    cover = t.cover_body if task == "po-pick-place" else t.cover_bodies[t.target]
    shift = np.array([0.12, 0.0, 0.0])  # cover and cube slid 12 cm together: the cube still under it
    for body in (cover, t.target_body):
        t.set_free_pose(sim, body, sim.data.xpos[body] + shift, 0.0)
    sim.forward()
    ev = t.evaluate(sim)
    assert not ev["cleared"] and ev["cover_clearance"] < 0
    t.set_free_pose(sim, cover, sim.data.xpos[t.target_body] + np.array([0.0, 0.10, 0.0]), 0.0)
    sim.forward()  # the cover set 10 cm beside the cube: its rim is past the cube's footprint
    ev = t.evaluate(sim)
    assert ev["cleared"] and ev["cover_clearance"] >= t.config.clear_margin
    assert ev["potential"] > -1.0


def test_po_pick_place_needs_the_cover_moved_first():
    env = make_env("po-pick-place", "franka", obs_mode="state", randomisation="none")
    env.reset(seed=0)
    sim, task = env.sim, env.task
    drop = task.drop_point(sim, task.config.half) - np.array([0, 0, 0.02])
    task.set_free_pose(sim, task.target_body, drop, 0.0)  # target teleported into the bin,
    task.set_free_pose(sim, task.cover_body, drop * [1, 1, 0], 0.0)  # the cover still over it
    sim.forward()
    ev = task.evaluate(sim)
    assert ev["in_bin"] and not ev["cleared"] and not ev["success"]
