"""The report pools only like with like, shows where runs got stuck and says what made its runs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from kgm3po.cli.main import _settings
from kgm3po.report.build import (
    Run,
    controls_table,
    cost_table,
    load_runs,
    provenance_line,
    run_variant,
    stage_table,
)
from kgm3po.reproduce.plans import CONTROLS
from kgm3po.train.frozen import FROZEN
from kgm3po.train.revisions import task_revisions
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


def _run(
    seed: int, variant: str, stages: dict[str, float] | None, mujoco: str | None, failed: float | None = None
) -> Run:
    summary = {"success": 0.5, "commit": "abc1234", "machine": "x86_64, 2 cores, Linux",
               "stages": {"pick-place": stages} if stages else None,
               "failures": {"pick-place": failed} if failed is not None else None,
               "provenance": {"packages": {"mujoco": mujoco}} if mujoco else None}  # fmt: skip
    return Run(Path(f"r{seed}"), "kg-m3po", "camera+kg", "pick-place", "franka", seed, "clean", [], summary,
               None, variant)  # fmt: skip


def test_stage_table_and_provenance_keep_variants_apart(monkeypatch):
    from kgm3po.train import frozen

    monkeypatch.delitem(frozen.FROZEN_BY_TASK, "pick-place", raising=False)  # the trainer's defaults: the main row
    shares = {"reach": 1.0, "grasp": 0.5, "lift": 0.5, "over_bin": 0.0, "in_bin": 0.0}
    runs = [_run(0, "", shares, "4.2.0"), _run(1, "", None, None), _run(0, "curriculum=expert-starts", shares, "4.2.0")]
    _, _, rows = stage_table(runs)
    assert [r[1] for r in rows] == ["kg-m3po", "kg-m3po [curriculum=expert-starts]"]
    assert rows[0][4] == "1" and rows[0][5].startswith("reach 1.00 · grasp 0.50") and "in_bin 0.00" in rows[0][5]
    assert rows[0][6] == "–"  # no seed's evaluation recorded the failure share
    line = provenance_line(runs)
    assert "commits abc1234" in line and "MuJoCo 4.2.0, unrecorded (1)" in line


def test_stage_table_says_how_many_episodes_ended_by_failure():
    shares = {"reach": 1.0, "grasp": 0.5, "lift": 0.5, "over_bin": 0.0, "in_bin": 0.0}
    _, header, rows = stage_table([_run(0, "", shares, None, 0.25), _run(1, "", shares, None, 0.75)])
    assert header[6] == "ended by failure" and rows[0][4] == "2" and rows[0][6] == "0.50"


def test_controls_table_pools_each_switch_apart_and_says_n():
    def run(agent: str, obs: str, seed: int, variant: str, success: float) -> Run:
        summary = {"success": success, "tasks": {"shell-pick": {"final_score": 1000 * success}}}
        noise = "clean" if obs == "camera+kg" else ""
        return Run(Path(f"{agent}{variant}{seed}"), agent, obs, "shell-pick", "franka", seed, noise, [], summary,
                   None, variant)  # fmt: skip

    runs = [run("kg-m3po", "camera+kg", s, "", 0.6) for s in range(3)]
    runs += [run("kg-m3po", "camera+kg", 0, "kg.updates=static", 0.2), run("m3po", "camera", 0, "memory=gru", 0.3)]
    runs += [run("kg-m3po", "camera+kg", 0, "curriculum=expert-starts", 0.9)]  # not a control: in no row
    _, _, rows = controls_table(runs)
    shell = {r[2]: r for r in rows if r[0] == "shell-pick"}
    assert shell["kg-m3po"][4] == "60 [60, 60] (n=3)" and shell["kg-m3po [kg.updates=static]"][4].endswith("(n=1)")
    assert shell["m3po [memory=gru]"][5] == "300 [300, 300] (n=1)"
    assert shell["kg-m3po [kg.relations.enabled=False]"][4] == "not run" and shell["m3po"][4] == "not run"
    assert all(r[4] == "not run" for r in rows if r[0] == "pick-place")


@pytest.mark.parametrize("control", CONTROLS, ids=lambda c: c.tag or c.agent)
def test_each_controls_switch_is_found_by_the_controls_table(control):
    """A run made with a control's ``--set`` value has that value as its variant, so its row finds it."""
    agent, kg = _settings([control.switch] if control.switch else [])
    cfg = {"agent": control.agent, "task": "shell-pick", **FROZEN, "agent_config": agent, "kg": kg}
    assert run_variant(cfg) == control.switch


def test_cost_rows_leave_resumed_runs_out_and_show_measured_cpu_hours():
    def run(seed: int, wall: float, resumed: list[int], cpu: float | None, **more) -> Run:
        summary = {"wall_s": wall, "core_hours": wall * 2 / 3600, "steps_per_s": 500_000 / wall,
                   "resumed_from": resumed, "cpu_hours": cpu, **more}  # fmt: skip
        return Run(Path(f"r{seed}"), "m3po", "camera", "pick-cube", "franka", seed, "", [], summary)

    runs = [
        run(0, 3600.0, [], None),
        run(1, 7200.0, [], 1.5, elapsed_s=7400.0, shared=True),
        run(2, 100.0, [250_000], 2.5, elapsed_s=5400.0),  # 2.5 CPU-h in 1.5 h: it had both cores
    ]
    _, header, rows = cost_table(runs)
    row = dict(zip(header, rows[0], strict=True))
    assert row["n"] == "2" and row["wall s"] == "5400" and row["left out"] == "1 resumed"
    assert row["CPU-h"] == "2.00 (n=2)"  # measured over every segment, so a resumed run counts here
    assert row["elapsed h"] == "1.78 (n=2)"
    assert row["ran"] == "1 alone, 1 not recorded, 1 shared"


def test_a_run_of_a_task_revised_since_is_kept_out_of_the_main_table(tmp_path: Path):
    run = tmp_path / "m3po-camera-shell-pick-franka-s0"
    committed = Path(__file__).parents[2] / "benchmarks/results/reproduce/single-task/m3po-camera-pick-cube-franka-s0"
    shutil.copytree(committed, run)
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "task": "shell-pick"}))
    (run / "settings.json").write_text("{}")  # no revisions recorded: the task's first
    (before,) = load_runs([tmp_path])
    assert before.label.startswith("m3po [") and "task shell-pick r1 (now r" in before.label
    (run / "settings.json").write_text(json.dumps({"task_revisions": task_revisions(["shell-pick"])}))
    (after,) = load_runs([tmp_path])
    assert "task shell-pick" not in after.label
