"""The online graph inside the env: memory in the PO tasks, tracking, tensors, determinism, queries, export."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kgm3po.envs import make_env
from kgm3po.envs.vector import make_vector_env
from kgm3po.knowledge import RELATIONS
from kgm3po.knowledge.tensors import feature_dim


@pytest.fixture(scope="module")
def po_env():
    env = make_env("po-pick", "franka", obs_mode="camera+kg")
    yield env
    env.close()


def test_po_target_is_remembered_from_the_scans_and_followed_when_lifted(po_env):
    env = po_env
    followed = 0
    for seed in range(8):
        if followed == 3:
            break
        obs, _ = env.reset(seed=seed)
        name = env.task.cube_names[env.task.target]
        iid = env.sim.scene.instance_id(name)
        assert (env.kg.last_frame.segmentation == iid).sum() == 0  # the wrist sees none of the target ...
        slot = env.kg.graph.index(name)
        node = env.kg.graph.nodes[slot]
        truth = env.sim.data.xpos[env.task.target_body]
        assert not node.visible and np.linalg.norm(node.box.centre - truth) < 0.015  # ... the graph has it
        assert obs["graph"]["mask"][slot] and obs["graph"]["goal_node"] == slot
        assert np.allclose(obs["graph"]["nodes"][slot, :3], node.box.centre, atol=1e-6)
        expert = env.task.expert()
        lifted_at, errors = None, []
        for t in range(40):
            action = expert.act(env.sim, env.task)
            if lifted_at is not None:  # keep lifting after success (the env allows stepping on)
                action = np.r_[0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0]
            env.step(action)
            truth = env.sim.data.xpos[env.task.target_body]
            if lifted_at is None and truth[2] > env.task.config.half + 0.03:
                lifted_at = t
            if lifted_at is not None:
                errors.append(np.linalg.norm(env.kg.graph.node(name).box.centre - truth))
                if t >= lifted_at + env.kg.cfg.refresh_every:
                    break
        if lifted_at is None:  # a randomised push can spoil the expert's grasp; try the next seed
            continue
        assert errors[-1] < 0.02 and truth[2] > 0.1, f"seed {seed}: the node did not follow ({errors})"
        followed += 1
    assert followed == 3


def test_graph_tensors_have_fixed_shapes_and_a_seed_fixes_them():
    a = make_env("pick-place", "franka", obs_mode="camera+kg")
    b = make_env("pick-place", "franka", obs_mode="camera+kg")
    try:
        rng = np.random.default_rng(0)
        actions = rng.uniform(-1, 1, (15, 7))
        runs = []
        for env in (a, b, a):
            obs, _ = env.reset(seed=11)
            seq = [obs["graph"]]
            for act in actions:
                obs, *_ = env.step(act)
                assert env.observation_space.contains(obs)
                seq.append(obs["graph"])
            runs.append(seq)
        g = runs[0][0]
        assert g["nodes"].shape == (16, feature_dim(384)) and g["nodes"].dtype == np.float32
        assert g["edges"].shape == (len(RELATIONS), 16, 16) and g["edges"].dtype == bool
        assert g["mask"].shape == (16,) and g["goal_node"].shape == ()
        for other in runs[1:]:
            for x, y in zip(runs[0], other, strict=True):
                for key in x:
                    np.testing.assert_array_equal(x[key], y[key])
    finally:
        a.close()
        b.close()


def test_graph_goes_through_the_vector_env():
    venv = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=1, obs_mode="camera+kg")
    try:
        obs, _ = venv.reset(seed=3)
        for _ in range(3):
            obs, *_ = venv.step(np.zeros((2, 7)))
        assert obs["graph"]["nodes"].shape == (2, 16, feature_dim(384))
        assert obs["graph"]["edges"].shape == (2, len(RELATIONS), 16, 16)
        assert obs["graph"]["goal_node"].shape == (2,) and np.all(obs["graph"]["goal_node"] >= 0)
    finally:
        venv.close()


def test_node_order_does_not_depend_on_the_target():
    env = make_env("pick-cube", "franka", obs_mode="camera+kg", kg={"source": "ground_truth"})
    try:
        orders, goals = set(), set()
        for seed in range(6):
            env.reset(seed=seed)
            orders.add(tuple(n.key for n in env.kg.graph))
            goals.add(int(env.kg.observation()["goal_node"]))
        assert orders == {("ee", "table", "cube_0", "cube_1", "cube_2")}
        assert len(goals) > 1  # the target's slot varies; only the goal query says which it is
    finally:
        env.close()


def test_queries_and_export():
    env = make_env("pick-place", "franka", obs_mode="camera+kg", kg={"source": "ground_truth"})
    try:
        env.reset(seed=0)
        g = env.kg.graph
        target = env.task.goal_target
        assert g.nodes[g.find(target)[0]].label == target
        assert g.find("bin") and not g.find("no such thing")
        assert (target, "table") in g.related("on", subject=target)
        assert ("bin", "table") in g.related("on", obj="table")
        doc = json.loads(json.dumps(g.to_json()))
        assert {n["key"] for n in doc["nodes"]} == {n.key for n in g}
        assert {"subject": "bin", "relation": "on", "object": "table"} in doc["edges"]
        nxg = g.to_networkx()
        assert set(nxg.nodes) == {n.key for n in g} and nxg.has_edge("bin", "table", key="on")
        with pytest.raises(ValueError, match="valid"):
            g.related("above")
    finally:
        env.close()


def test_bad_graph_settings_are_one_line_errors():
    with pytest.raises(ValueError, match="obs_mode='camera\\+kg'"):
        make_env("pick-cube", "franka", obs_mode="camera", kg={"source": "perception"})
    with pytest.raises(ValueError, match="valid sources: perception, ground_truth"):
        make_env("pick-cube", "franka", obs_mode="camera+kg", kg={"source": "lidar"})
    with pytest.raises(ValueError, match="valid presets: clean, low, high"):
        make_env("pick-cube", "franka", obs_mode="camera+kg", kg={"noise": "medium"})
    with pytest.raises(ValueError, match="unknown graph setting"):
        make_env("pick-cube", "franka", obs_mode="camera+kg", kg={"nmax": 8})
    with pytest.raises(ValueError, match="n_max"):
        make_env("pick-cube", "franka", obs_mode="camera+kg", kg={"n_max": 3})


def test_a_cover_that_slips_in_the_grasp_stays_held_and_lands_where_it_is():
    """po-pick-place, seed 0: the cover's knob slips in the expert's grasp while it is carried (the fingers
    tighten); the cover stays held, so its cloud follows the hand, the gripper is never read as inside it,
    and once set down its belief is within 1 cm of the truth."""
    from kgm3po.measure.graph_quality import reference_graph

    env = make_env("po-pick-place", "franka", obs_mode="camera+kg")
    env.reset(seed=0)
    ref = reference_graph(env)
    ref.reset(env.kg.last_frame, np.random.default_rng(0))
    expert, inside = env.task.expert(), RELATIONS.index("inside")
    ee, cover = env.kg.graph.index("ee"), env.kg.graph.index("cover")
    carried, lapses = 0, 0
    for _ in range(env.task.horizon):
        _, _, term, trunc, _ = env.step(expert.act(env.sim, env.task))
        ref.step(env.kg.last_frame)
        if env.sim.data.xpos[env.task.cover_body][2] > env.task.cover_start[2] + 0.02:  # lifted off the table
            carried += 1
            lapses += env.kg.source.held != "cover"
        assert not env.kg.graph.edges[inside, ee, cover]
        if term or trunc:
            break
    env.close()
    truth = ref.graph.node("cover").box.centre
    assert carried >= 3 and lapses == 0
    assert np.linalg.norm(env.kg.graph.node("cover").box.centre - truth) < 0.01


def _expert_episode(task: str, seed: int, steps: int, kg: dict | None = None):
    """The env after ``steps`` steps of the scripted expert from reset ``seed``, as ``kgm3po graph-eval`` runs
    it, with the ground-truth graph beside it."""
    from kgm3po.eval.rollouts import policy_fn
    from kgm3po.measure.graph_quality import reference_graph

    env = make_env(task, "franka", obs_mode="camera+kg", kg=kg)
    act, on_reset = policy_fn(env, "expert", 0)
    env.reset(seed=seed)
    on_reset()
    ref = reference_graph(env)
    ref.reset(env.kg.last_frame, np.random.default_rng(seed))
    for _ in range(steps):
        env.step(act())
        ref.step(env.kg.last_frame)
    return env, ref


@pytest.mark.parametrize("kg", [None, {"perception.stale_share": 2.0}], ids=["default", "no-stale-rule"])
def test_a_cube_knocked_away_unseen_is_not_fused_at_two_places(kg):
    """po-pick-place, seed 19: the arm knocks cube_1 10 cm while it is out of view; the wrist then sees through
    where it stood (half its cloud gone) and, at the next refresh, one fresh point of it far away. That point
    waits for the tracker (the cloud is stale), which relocates the cube a step later: refitted at the next
    refresh, its box is a cube's. Without the rule the two positions fuse into one box 16 cm long."""
    env, ref = _expert_episode("po-pick-place", 19, 31, kg)
    extent = env.kg.source.fitted["cube_1"].extent
    error = np.linalg.norm(env.kg.graph.node("cube_1").box.centre - ref.graph.node("cube_1").box.centre)
    env.close()
    if kg is None:
        assert extent.max() < 0.07 and error < 0.025
    else:
        assert extent.max() > 0.1


@pytest.mark.parametrize("kg", [None, {"perception.extents_slack": 1.0}], ids=["default", "no-slack-rule"])
def test_a_patch_of_a_resting_cover_does_not_move_it(kg):
    """po-pick-place, seed 16, step 20: the wrist sees only a 3 x 1 cm patch at the foot of the set-down
    cover. Aligning that patch's top with the cover's top explains it (it lands on the top face), but the
    cover did not move: with the x-y slack rule the extents shift is not tried and the cover stays put.
    Without it the cover sinks 9 cm into the table."""
    env, ref = _expert_episode("po-pick-place", 16, 20, kg)
    error = np.linalg.norm(env.kg.graph.node("cover").box.centre - ref.graph.node("cover").box.centre)
    env.close()
    assert (error < 0.015) == (kg is None)


def test_a_static_graph_keeps_the_reset_build_and_no_relations_means_no_edges():
    """The ablations of ``KGConfig``: ``updates=static`` leaves every object node as the reset built it while
    the lifted cube moves (the gripper's node still follows the arm); ``relations=none`` gives no edge."""
    from kgm3po.knowledge.config import kg_config

    env = make_env("pick-cube", "franka", obs_mode="camera+kg", kg={"updates": "static", "relations": "none"})
    assert env.kg.cfg == kg_config({"updates": "static", "relations.enabled": False})
    obs, _ = env.reset(seed=0)
    name = env.task.cube_names[env.task.target]
    start = env.kg.graph.node(name).box.centre.copy()
    ee_start = env.kg.graph.nodes[0].box.centre.copy()
    expert = env.task.expert()
    for _ in range(env.task.horizon):
        obs, _, term, trunc, _ = env.step(expert.act(env.sim, env.task))
        assert not env.kg.graph.edges.any() and not obs["graph"]["edges"].any()
        if term or trunc:
            break
    moved = np.linalg.norm(env.sim.data.xpos[env.task.target_body] - start)
    assert moved > 0.03  # the cube was lifted ...
    assert np.array_equal(env.kg.graph.node(name).box.centre, start)  # ... and the graph did not follow
    assert np.linalg.norm(env.kg.graph.nodes[0].box.centre - ee_start) > 0.03
    env.close()
    with pytest.raises(ValueError, match="updates"):
        make_env("pick-cube", "franka", obs_mode="camera+kg", kg={"updates": "sometimes"})
