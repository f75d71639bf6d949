"""shell-pick: the scan sees the cubes before the covers come down, so only the scene graph knows which cover
hides the target; a policy without memory cannot."""

from __future__ import annotations

import numpy as np

from kgm3po.envs import make_env
from kgm3po.measure.visibility import visibility


def test_the_graph_holds_the_hidden_target_at_step_0_and_the_wrist_view_does_not():
    env = make_env("shell-pick", "franka", obs_mode="camera+kg")
    errors, inside = [], 0
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        task, g = env.task, env.kg.graph
        key = task.cube_names[task.target]
        assert not np.any(env.kg.last_frame.segmentation == env.sim.scene.instance_id(key))  # no target pixel
        slot = g.index(key)
        assert g.nodes[slot] is not None and int(obs["graph"]["goal_node"]) == slot  # the goal query finds it
        errors.append(np.linalg.norm(g.nodes[slot].box.centre - env.sim.data.xpos[task.target_body]))
        inside += "inside" in {r for a, r, b in g.triples() if a == key and b == f"cover_{task.target}"}
        cover = env.sim.data.xpos[task.cover_bodies[task.target]]
        assert np.linalg.norm(cover[:2] - env.sim.data.xpos[task.target_body][:2]) < 0.01  # covered, on the table
    assert np.median(errors) <= 0.01 and max(errors) <= 0.02
    assert inside >= 8  # the rest: the scans' box of a far cube pokes out of its cover's box, and only "near" holds
    again = make_env("shell-pick", "franka", obs_mode="camera+kg")
    first, _ = env.reset(seed=3)
    second, _ = again.reset(seed=3)
    for k, v in first["graph"].items():
        np.testing.assert_array_equal(v, second["graph"][k], err_msg=k)  # the same seed, the same graph


def test_without_memory_a_policy_is_capped_and_chance_never_sees_the_target():
    out = visibility("shell-pick", "franka", 50)
    p = out["policies"]
    assert out["memoryless_ceiling"] <= 0.40 and p["expert"]["success_rate"] >= 0.9
    assert p["random"]["never_in_view"] >= 0.9 and p["random"]["success_rate"] <= 0.05
    assert p["memoryless"]["first_in_view_median"] is not None  # it does uncover the target when it guesses right
