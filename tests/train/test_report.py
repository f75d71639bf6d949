"""The report pools only like with like, shows where runs got stuck and says what made its runs."""

from __future__ import annotations

from pathlib import Path

from kgm3po.train.report import Run, provenance_line, run_variant, stage_table
from kgm3po.train.trainer import training_reward_weights

LEVELS = training_reward_weights(0.8, ["pick-place"])


def test_run_variant_names_only_the_settings_that_differ_from_the_defaults():
    base = {"agent": "kg-m3po", "task": "pick-place", "curriculum": "default", "reward_weights": LEVELS}
    assert run_variant(base) == ""
    assert run_variant({**base, "agent_config": {"gamma": 0.8}}) == ""  # equal to the default: no variant
    assert run_variant({**base, "curriculum": "expert-starts"}) == "curriculum=expert-starts"
    weights = {**LEVELS, "staged": 0.5, "proximity": 0.0}
    assert run_variant({**base, "reward_weights": weights}) == "reward.proximity=0.0, reward.staged=0.5"
    staged = {**training_reward_weights(0.8, ["pick-place"], "staged"), "collision": -0.05}
    assert run_variant({**base, "reward_weights": staged}) == "shaping=staged, reward.collision=-0.05"
    assert run_variant({**base, "agent_config": {"size": "tiny"}}) == "size=tiny"


def _run(seed: int, variant: str, stages: dict[str, float] | None, mujoco: str | None) -> Run:
    summary = {"success": 0.5, "commit": "abc1234", "machine": "x86_64, 2 cores, Linux",
               "stages": {"pick-place": stages} if stages else None,
               "provenance": {"packages": {"mujoco": mujoco}} if mujoco else None}  # fmt: skip
    return Run(Path(f"r{seed}"), "kg-m3po", "camera+kg", "pick-place", "franka", seed, "clean", [], summary,
               None, variant)  # fmt: skip


def test_stage_table_and_provenance_keep_variants_apart():
    shares = {"reach": 1.0, "grasp": 0.5, "lift": 0.5, "over_bin": 0.0, "in_bin": 0.0}
    runs = [_run(0, "", shares, "4.2.0"), _run(1, "", None, None), _run(0, "curriculum=expert-starts", shares, "4.2.0")]
    _, _, rows = stage_table(runs)
    assert [r[1] for r in rows] == ["kg-m3po", "kg-m3po [curriculum=expert-starts]"]
    assert rows[0][4] == "1" and rows[0][5].startswith("reach 1.00 · grasp 0.50") and "in_bin 0.00" in rows[0][5]
    line = provenance_line(runs)
    assert "commits abc1234" in line and "MuJoCo 4.2.0, unrecorded (1)" in line
