"""pick-cube specifics: randomisation, the success condition, failure."""

from __future__ import annotations

import numpy as np

from kgm3po.envs import make_env


def test_reset_randomises_layout_colours_and_target():
    env = make_env("pick-cube", "franka", obs_mode="state")
    layouts, targets, goals = [], set(), set()
    for seed in range(12):
        env.reset(seed=seed)
        pos = np.array([env.sim.data.xpos[b][:2] for b in env.task.cube_bodies])
        layouts.append(pos)
        targets.add(env.task.target)
        goals.add(env.task.goal)
        assert len(set(env.task.colours)) == 3
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)[np.triu_indices(3, 1)]
        assert d.min() >= 2 * env.task.config.cube_clearance - 1e-9
    assert len(targets) == 3 and len(goals) > 5
    assert np.std(np.array(layouts)[:, 0, 0]) > 0.03


def test_success_needs_grasp_and_lift():
    env = make_env("pick-cube", "franka", obs_mode="state")
    env.reset(seed=0)
    sim, task = env.sim, env.task
    body = task.cube_bodies[task.target]
    task.set_free_pose(sim, body, np.array([0.5, 0.0, 0.2]), 0.0)  # floating high, not held
    sim.forward()
    ev = task.evaluate(sim)
    assert ev["target_height"] > 0.05 and not ev["grasped"] and not ev["success"]


def test_cube_off_the_table_is_a_failure():
    env = make_env("pick-cube", "franka", obs_mode="state")
    env.reset(seed=0)
    task = env.task
    task.set_free_pose(env.sim, task.cube_bodies[1], np.array([0.5, 0.0, -0.3]), 0.0)
    env.sim.forward()
    _, _, term, trunc, info = env.step(np.zeros(7))
    assert term and not trunc and info["privileged"]["failure"] == 1.0
