"""Every baseline under both input regimes through the real CLI: a tiny run checkpoints, resumes to a longer
budget and evaluates (IMPALA's Ray run is in test_ray_collect.py)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tests.train.test_trainer import kgm3po

TINY = ["--num-envs", "2", "--eval-episodes", "1", "--workers", "0", "--update-threads", "1", "--set", "rollout=8"]


@pytest.mark.parametrize("obs", ["camera", "camera+kg"])
@pytest.mark.parametrize("agent", ["ppo", "sac"])
def test_train_resume_eval(tmp_path: Path, agent: str, obs: str):
    run = tmp_path / "run"
    settings = ["--set", "learning_starts=16", "--set", "batch_size=8"] if agent == "sac" else ["--set", "hidden=32"]
    common = ["--agent", agent, "--obs", obs, "--checkpoint-every", "16", "--eval-every", "1000", "--no-video"]
    common += ["--final-eval-episodes", "1", "--out", str(run), *TINY, *settings]
    kgm3po("train", *common, "--steps", "32")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["agent"] == agent and cfg["obs"] == obs
    assert len(list((run / "checkpoints").glob("ckpt_*.pt"))) >= 1
    kgm3po("train", *common, "--steps", "64", "--resume")
    summary = json.loads((run / "eval.json").read_text())
    assert summary["step"] == 64 and summary["resumed_from"] == [32]
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [r["step"] for r in rows] == ["32", "64"]  # one final-evaluation row per run segment
    ev = json.loads(kgm3po("eval", "--run", str(run), "--episodes", "1", "--json").stdout)
    assert 0 <= ev["normalized_score"] <= 1000
