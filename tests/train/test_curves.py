"""Curve labels name what distinguishes runs: agent, obs, task, training reward weights and ``--set`` overrides."""

from __future__ import annotations

from kgm3po.train.curves import run_label


def test_run_label_shows_reward_weights_and_agent_overrides():
    cfg = {"agent": "kg-m3po", "obs": "camera+kg", "reward_weights": {"proximity": 0.05}}
    assert run_label(cfg, "po-pick") == "kg-m3po (camera+kg) / po-pick [proximity 0.05]"
    cfg["agent_config"] = {"planner": False, "bonus": False}
    assert run_label(cfg, "po-pick") == "kg-m3po (camera+kg) / po-pick [proximity 0.05] {bonus=False, planner=False}"
    assert run_label({"agent": "ppo", "obs": "camera", "agent_config": {}}, "pick-cube") == "ppo (camera) / pick-cube"
