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


def test_fingertips_pressing_on_the_top_face_are_not_a_grasp():
    """Both fingers touch the cube from above with the gripper closed: touching, not grasping."""
    env = make_env("pick-cube", "franka", obs_mode="state", randomisation="none")
    env.reset(seed=0)
    sim, task = env.sim, env.task
    mask = task.cube_geom_masks[task.target]
    touched = False
    for _ in range(24):
        tcp, _ = sim.tcp_pose()
        above = task.target_pos(sim) + np.array([0.0, 0.0, 0.01])  # TCP 1 cm above the centre: the tips hit the top
        move = np.clip((above - tcp) / 0.05, -1, 1)
        env.step(np.r_[move, 0.0, 0.0, 0.0, 1.0])
        touched |= sim.touching(sim._left, mask) and sim.touching(sim._right, mask)
        assert not sim.grasping(mask)
    assert touched  # the test did press on the cube


def test_the_experts_side_grasp_is_a_grasp():
    env = make_env("pick-cube", "franka", obs_mode="state", randomisation="none")
    env.reset(seed=1)
    expert = env.task.expert()
    expert.reset()
    grasped = []
    for _ in range(24):
        _, _, term, trunc, info = env.step(expert.act(env.sim, env.task))
        grasped.append(env.task.evaluate(env.sim)["grasped"])
        if term or trunc:
            break
    assert info["success"] and any(grasped)
