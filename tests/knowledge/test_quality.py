"""Graph quality: a graph against itself is perfect; errors and wrong edges are counted."""

from __future__ import annotations

import copy

import numpy as np

from kgm3po.envs import make_env
from kgm3po.knowledge.quality import QualityTally
from kgm3po.knowledge.relations import RELATIONS
from kgm3po.measure.graph_quality import evaluate_graph


def test_identical_graphs_score_perfectly_and_perturbations_are_counted():
    env = make_env("pick-place", "franka", obs_mode="camera+kg", kg={"source": "ground_truth"})
    env.reset(seed=2)
    ref = env.kg.graph
    for n in ref:
        n.visible = True
    tally = QualityTally()
    tally.add(ref, ref)
    s = tally.summary()
    assert s["centre_err_m"] == 0.0 and s["box_iou"] == 1.0 and s["node_recall"] == 1.0
    assert s["relations"]["on"]["precision"] == 1.0 and s["relations"]["on"]["recall"] == 1.0
    test = copy.deepcopy(ref)
    cube = test.node("cube_0")
    cube.box.centre = cube.box.centre + np.array([0.03, 0.0, 0.0])
    on = RELATIONS.index("on")
    test.edges[on] = False
    tally = QualityTally()
    tally.add(test, ref)
    s = tally.summary()
    assert np.isclose(s["centre_err_m"] * (len([n for n in ref if n.key not in ("ee", "table")])), 0.03)
    assert s["relations"]["on"]["recall"] == 0.0 and s["relations"]["on"]["precision"] is None
    env.close()


def test_perception_quality_on_a_few_expert_episodes():
    res = evaluate_graph("pick-cube", "franka", episodes=3, seed=0)
    assert res["steps"] > 20 and res["node_recall"] == 1.0
    assert res["centre_err_m"] < 0.01
    assert res["relations"]["on"]["precision"] >= 0.9 and res["relations"]["on"]["recall"] >= 0.9
    assert res["update_ms"] > 0
