"""Every baseline under its input regimes through the real CLI: a tiny run on camera+kg checkpoints, resumes to
a longer budget and evaluates; on camera (and state) it finishes with its evaluation; TD-MPC2 and DreamerV3 also
multi-task after a SIGKILL (IMPALA's Ray run is in test_ray_collect.py)."""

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


def _common(run: Path, agent: str, obs: str) -> list[str]:
    common = ["--agent", agent, "--obs", obs, "--checkpoint-every", "16", "--eval-every", "1000", "--no-video"]
    return [*common, "--final-eval-episodes", "1", "--out", str(run), *TINY, *SETTINGS[agent]]


@pytest.mark.parametrize("agent", ["ppo", "sac", "tdmpc2", "dreamerv3"])
def test_train_resume_eval(tmp_path: Path, agent: str):
    """The full cycle on camera+kg (the graph observation through checkpoint, resume and evaluation)."""
    run = tmp_path / "run"
    common = _common(run, agent, "camera+kg")
    kgm3po("train", *common, "--steps", "32")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["agent"] == agent and cfg["obs"] == "camera+kg"
    assert len(list((run / "checkpoints").glob("ckpt_*.pt"))) >= 1
    kgm3po("train", *common, "--steps", "64", "--resume")
    summary = json.loads((run / "eval.json").read_text())
    assert summary["step"] == 64 and summary["resumed_from"] == [32]
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [r["step"] for r in rows] == ["32", "64"]  # one final-evaluation row per run segment
    ev = json.loads(kgm3po("eval", "--run", str(run), "--episodes", "1", "--json").stdout)
    assert 0 <= ev["normalized_score"] <= 1000


@pytest.mark.parametrize(
    ("agent", "obs"),
    [(a, "camera") for a in ("ppo", "sac")] + [(a, o) for a in ("tdmpc2", "dreamerv3") for o in ("camera", "state")],
)
def test_train_on_the_other_inputs(tmp_path: Path, agent: str, obs: str):
    """Camera and privileged state: a run finishes, checkpoints and ends with its evaluation
    (resume and ``eval`` do not depend on the input, and are covered above)."""
    run = tmp_path / "run"
    kgm3po("train", *_common(run, agent, obs), "--steps", "32")
    summary = json.loads((run / "eval.json").read_text())
    assert summary["step"] == 32 and json.loads((run / "config.json").read_text())["obs"] == obs
    assert len(list((run / "checkpoints").glob("ckpt_*.pt"))) >= 1
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert rows and rows[-1]["step"] == "32"


@pytest.mark.parametrize("agent", ["tdmpc2", "dreamerv3"])
def test_resumes_after_sigkill(tmp_path: Path, agent: str):
    """Multi-task (``--task all``, one env per task): the run resumes from its last checkpoint and evaluates
    every task."""
    run = tmp_path / "run"
    args = ["train", *_common(run, agent, "camera")]
    args += ["--task", "all", "--num-envs", "6", "--checkpoint-every", "48"]
    saved = kill_after_two_checkpoints(args, run / "checkpoints")
    kgm3po(*args, "--steps", str(saved[-1] + 48), "--resume")
    summary = json.loads((run / "eval.json").read_text())
    assert summary["step"] == saved[-1] + 48 and summary["resumed_from"] == [saved[-1]]
    assert len(summary["tasks"]) == 6
