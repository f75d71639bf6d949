"""Overlapped collection (``TrainConfig.overlap``): the acting copy is one update behind, its rollouts carry
the acting weights' log-probabilities, a seed fixes the run, and a killed run resumes."""

from __future__ import annotations

import copy
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import ray
import torch

from kgm3po.agents import make_agent
from kgm3po.agents.common import gaussian_log_prob
from kgm3po.train.trainer import TrainConfig, overlaps
from tests.train.processes import ray_procs_of_session, wait_gone

TINY = ["--num-envs", "2", "--workers", "0", "--set", "rollout=8", "--set", "size=tiny", "--update-threads", "1"]
TINY += ["--eval-episodes", "1", "--final-eval-episodes", "1", "--no-video"]


def _logprob(agent, ro) -> torch.Tensor:
    """Log-density of the rollout's raw actions under the agent's current policy, at the stored observations."""
    obs = {k: v.flatten(0, 1) for k, v in ro.obs.items()}
    with torch.no_grad():
        z, e = agent.model.encode(obs)
        mean, log_std = agent.model.policy(z, e)
    return gaussian_log_prob(ro.extras["raw_action"].flatten(0, 1), mean, log_std)


def test_which_runs_overlap():
    assert overlaps(TrainConfig(agent="kg-m3po", overlap=True)) and overlaps(TrainConfig(agent="ppo", overlap=True))
    assert not overlaps(TrainConfig(agent="kg-m3po", overlap=False))
    assert not overlaps(TrainConfig(agent="sac", overlap=True)) and not overlaps(
        TrainConfig(agent="impala", overlap=True)
    )


def test_the_acting_copy_is_one_update_behind():
    from kgm3po.train.ray_collect import RayCollector

    assert not ray.is_initialized()
    torch.set_num_threads(1)
    cfg = TrainConfig(agent="m3po", num_envs=2, workers=0, agent_config={"rollout": 8, "size": "tiny"})
    col = RayCollector(cfg, seed=0, actors=1, batch=1, workers=0)
    try:
        agent = make_agent("m3po", col.observation_space, col.action_dim, cfg.task_slots, config=cfg.agent_settings)
        rng = np.random.default_rng(0)
        ro0, _ = col.collect(agent, rng)
        assert (ro0.T, ro0.N) == (8, 2)
        torch.testing.assert_close(ro0.extras["logprob"].flatten(), _logprob(agent, ro0), rtol=1e-4, atol=1e-4)
        before = copy.deepcopy(agent)
        agent.update(ro0)
        ro1, _ = col.collect(agent, rng)  # launched as ro0 came back: with the weights before that update
        stored = ro1.extras["logprob"].flatten()
        torch.testing.assert_close(stored, _logprob(before, ro1), rtol=1e-4, atol=1e-4)
        assert (stored - _logprob(agent, ro1)).abs().max() > 1e-3
        assert col.plan_s > 0 and col.env_s > 0 and col.act_s >= col.plan_s  # M3PO plans early in training
    finally:
        col.close()
    assert not ray.is_initialized()


def _train(run: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "kgm3po.cli.main", "train", "--agent", "kg-m3po", "--overlap", "--out", str(run)]
    cmd += [*TINY, *extra]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _rows(run: Path) -> list[dict[str, str]]:
    return list(csv.DictReader((run / "metrics.csv").open()))


def test_same_seed_same_metrics(tmp_path: Path):
    args = ["--steps", "64", "--eval-every", "32", "--checkpoint-every", "32"]
    procs = [_train(tmp_path / name, *args) for name in ("a", "b")]  # side by side: each mostly waits on Ray
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-3000:]
    a, b = _rows(tmp_path / "a"), _rows(tmp_path / "b")
    assert [r["step"] for r in a] == ["32", "64"] and a == b
    shares = json.loads((tmp_path / "a" / "eval.json").read_text())["time_shares"]
    assert abs(sum(shares.values()) - 1) < 0.01 and shares["env"] > 0 and shares["update"] > 0


def test_a_killed_run_resumes_from_its_checkpoint(tmp_path: Path):
    run = tmp_path / "run"
    proc = _train(run, "--steps", "1000000", "--eval-every", "1000", "--checkpoint-every", "16")
    deadline = time.time() + 300
    while time.time() < deadline and len(list((run / "checkpoints").glob("ckpt_*.pt"))) < 2:
        time.sleep(0.2)
    assert proc.poll() is None, proc.stderr.read()[-2000:] if proc.stderr else ""
    ray_procs = ray_procs_of_session(proc.pid)
    assert ray_procs, "the run started no Ray process"
    os.killpg(proc.pid, signal.SIGKILL)  # the whole session, Ray's processes with it
    proc.wait(timeout=60)
    assert not wait_gone(ray_procs, wait_s=20.0)
    saved = sorted(int(p.stem.split("_")[1]) for p in (run / "checkpoints").glob("ckpt_*.pt"))
    resumed = _train(
        run, "--steps", str(saved[-1] + 16), "--eval-every", "1000", "--checkpoint-every", "16", "--resume"
    )
    _, err = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, err[-3000:]
    summary = json.loads((run / "eval.json").read_text())
    assert summary["step"] == saved[-1] + 16 and summary["resumed_from"] == [saved[-1]]
