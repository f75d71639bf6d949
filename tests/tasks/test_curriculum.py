"""Curriculum terms change task tolerances, randomisation ranges and reward weights with progress."""

from __future__ import annotations

import pytest

from kgm3po.envs import make_env
from kgm3po.tasks.curriculum import CurriculumTerm, linear, preset_terms, reward_weight


def test_linear_schedule():
    assert linear(0, 1.0, 3.0, 100) == 1.0
    assert linear(50, 1.0, 3.0, 100) == 2.0
    assert linear(10_000, 1.0, 3.0, 100) == 3.0
    assert linear(50, 1.0, 3.0, 100, begin=50) == 1.0


def test_default_curriculum_drives_the_env():
    env = make_env("pick-cube", "franka", obs_mode="state", curriculum="default")
    v0 = env.set_progress(0)
    assert env.task.config.lift_height == pytest.approx(0.03) and env.events.scale == 0.0
    assert env.rewards.terms["potential"].weight == pytest.approx(5.0)
    v1 = env.set_progress(10_000_000)
    assert env.task.config.lift_height == pytest.approx(0.05) and env.events.scale == 1.0
    assert env.rewards.terms["potential"].weight == pytest.approx(2.0)
    assert set(v0) == set(v1) == {t.name for t in preset_terms("default")}


def test_custom_term_and_bad_input():
    term = CurriculumTerm("succ_bonus", reward_weight, {"term": "success", "start": 20.0, "end": 10.0, "steps": 10})
    env = make_env("pick-place", "ur5e", obs_mode="state", curriculum=[term])
    assert env.set_progress(5) == {"succ_bonus": 15.0}
    with pytest.raises(ValueError, match="step"):
        env.set_progress(-1)
    with pytest.raises(ValueError, match="valid presets"):
        make_env("pick-place", "ur5e", curriculum="fast")


def test_an_explicit_reward_weight_is_not_overwritten_by_the_curriculum():
    env = make_env("pick-cube", "franka", obs_mode="state", curriculum="default", reward_weights={"potential": 0.0})
    values = env.set_progress(100_000)
    assert "shaping" not in values and env.task.config.lift_height == pytest.approx(0.04)  # the others still run
    assert env.rewards.terms["potential"].weight == 0.0
