"""Every baseline under its input regimes through the real CLI: a tiny run checkpoints, resumes to a longer
budget and evaluates; TD-MPC2 and DreamerV3 also multi-task after a SIGKILL (IMPALA's Ray run is in
test_ray_collect.py)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tests.train.test_trainer import kgm3po, kill_after_two_checkpoints

TINY = ["--num-envs", "2", "--eval-episodes", "1", "--workers", "0", "--update-threads", "1", "--set", "rollout=8"]
TINY += ["--no-overlap"]


SETTINGS = {
    "ppo": ["--set", "hidden=32"],
    "sac": ["--set", "learning_starts=16", "--set", "batch_size=8"],
    "tdmpc2": ["--set", "learning_starts=16", "--set", "batch_size=8", "--set", "size=tiny"],
    "dreamerv3": ["--set", "learning_starts=16", "--set", "batch_size=2", "--set", "seq_len=8", "--set", "size=tiny"],
}
"""Per-agent ``--set`` values that keep a run tiny."""


@pytest.mark.parametrize(
    ("agent", "obs"),
    [(a, o) for a in ("ppo", "sac") for o in ("camera", "camera+kg")]
    + [(a, o) for a in ("tdmpc2", "dreamerv3") for o in ("camera", "camera+kg", "state")],
)
def test_train_resume_eval(tmp_path: Path, agent: str, obs: str):
    run = tmp_path / "run"
    settings = SETTINGS[agent]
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


@pytest.mark.parametrize("agent", ["tdmpc2", "dreamerv3"])
def test_resumes_after_sigkill(tmp_path: Path, agent: str):
    """Multi-task (``--task all``, one env per task): the run resumes from its last checkpoint and evaluates
    every task."""
    run = tmp_path / "run"
    args = ["train", "--agent", agent, "--eval-every", "1000", "--checkpoint-every", "16", "--no-video"]
    args += ["--final-eval-episodes", "1", "--out", str(run), *TINY, *SETTINGS[agent]]
    args += ["--task", "all", "--num-envs", "6", "--checkpoint-every", "48"]
    saved = kill_after_two_checkpoints(args, run / "checkpoints")
    kgm3po(*args, "--steps", str(saved[-1] + 48), "--resume")
    summary = json.loads((run / "eval.json").read_text())
    assert summary["step"] == saved[-1] + 48 and summary["resumed_from"] == [saved[-1]]
    assert len(summary["tasks"]) == 6
