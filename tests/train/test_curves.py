"""``run_summary`` on hand-made curves: final score, AUC and steps to the threshold as defined."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from kgm3po.train.summary import run_summary


def _run(tmp_path: Path, rows: list[tuple[int, float, float, str]], task: str = "pick-cube") -> Path:
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"task": task, "agent": "m3po", "robot": "franka", "seed": 0}))
    with (run / "metrics.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "return", "success", "normalized_score", "seed", "task"])
        for step, success, score, t in rows:
            w.writerow([step, 0.0, success, score, 0, t])
    return run


def test_final_auc_and_steps_to_threshold(tmp_path: Path):
    run = _run(tmp_path, [(200, 0.5, 500.0, "pick-cube"), (100, 0.0, 100.0, "pick-cube"),
                          (300, 0.8, 700.0, "pick-cube"), (400, 0.9, 650.0, "pick-cube")])  # fmt: skip
    s = run_summary(run)["pick-cube"]
    assert s["evaluations"] == 4 and s["last_step"] == 400 and s["success"] == pytest.approx(0.9)
    assert s["final_score"] == pytest.approx((500 + 700 + 650) / 3)  # the last three evaluations, by step
    assert s["auc"] == pytest.approx((100 + 500 + 700 + 650) / 4)
    assert s["steps_to_600"] == 300
    assert run_summary(run, threshold=800.0)["pick-cube"]["steps_to_800"] is None


def test_multi_task_runs_are_summarised_per_task(tmp_path: Path):
    run = _run(tmp_path, [(100, 0.0, 50.0, "pick-cube"), (100, 1.0, 900.0, "po-pick")], task="all")
    s = run_summary(run)
    assert set(s) == {"pick-cube", "po-pick"}
    assert s["po-pick"]["steps_to_600"] == 100 and s["pick-cube"]["steps_to_600"] is None
    assert s["pick-cube"]["final_score"] == pytest.approx(50.0)
