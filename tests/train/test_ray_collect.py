"""IMPALA's Ray actors: collection from 2 local actors, a crashed actor, the CLI end to end with resume, and
no Ray process left behind."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import ray
import torch

from kgm3po.agents import make_agent
from kgm3po.envs.registry import make_env
from kgm3po.tasks import TASK_ORDER
from kgm3po.train.trainer import TrainConfig
from tests.train.processes import descendants, ray_procs_of_session, wait_gone


def _assert_gone(procs: dict[int, str]) -> None:
    left = wait_gone(procs, wait_s=10.0)
    assert not left, f"Ray processes left behind: {left}"


def test_two_actors_collect_interleaved_tasks_and_shut_down():
    from kgm3po.train.ray_collect import RayCollector

    assert not ray.is_initialized()
    before = descendants(os.getpid(), ray_only=True)
    torch.set_num_threads(1)
    cfg = TrainConfig(task="all", agent="impala", obs="camera", num_envs=4, agent_config={"rollout": 8})
    env = make_env(cfg.tasks[0], cfg.robot, obs_mode=cfg.obs)
    agent = make_agent("impala", env.observation_space, 7, len(TASK_ORDER), cfg.agent_config)
    env.close()
    rng = np.random.default_rng(0)
    col = RayCollector(cfg, seed=0)
    try:
        assert ray.is_initialized()
        ro, _ = col.collect(agent, rng)
        ours = {pid: cmd for pid, cmd in descendants(os.getpid(), ray_only=True).items() if pid not in before}
        assert ours, "no Ray process found below this test"
        assert (ro.T, ro.N) == (8, 4) and ro.extras["version"].eq(0).all()
        # actor 0 holds envs 0-1, actor 1 envs 2-3: the tasks interleave as in the trainer's vector env
        assert ro.obs["task_id"][0].argmax(-1).tolist() == [0, 1, 2, 3]
        assert np.isfinite(agent.update(ro)["policy_loss"])
        ro2, _ = col.collect(agent, rng)  # launched before that update: one update behind
        assert (ro2.T, ro2.N) == (8, 4) and agent.update(ro2)["policy_lag"] == 1.0
        assert col.act_s > 0
        col.batch = 1  # learner_batch 1: the first finished unroll; the other actor keeps going
        ro3, episodes = col.collect(agent, rng)
        assert ro3.N == 2 and ro3.obs["task_id"][0].argmax(-1).tolist() in ([0, 1], [2, 3])
        # that actor's steps 17-24: its envs' first (24-step) episodes end, each with its reward-term sums
        assert len(episodes) >= 1 and len(col.term_sums) == len(episodes)
        for (ret, _), terms in zip(episodes, col.term_sums, strict=True):
            assert {"success", "potential", "time"} <= set(terms) and np.isclose(sum(terms.values()), ret, atol=1e-6)
        col.batch = 2
        ray.kill(col._actors[1])
        with pytest.raises(RuntimeError, match="IMPALA actor 1 of 2 failed") as err:
            for _ in range(3):  # an unroll that finished before the kill still comes back; the next one fails
                col.collect(agent, rng)
        assert "\n" not in str(err.value)
    finally:
        col.close()
    col.close()  # idempotent
    assert not ray.is_initialized()
    _assert_gone(ours)


def test_envs_must_split_evenly_over_the_actors():
    with pytest.raises(ValueError, match="--num-envs 3 must be a multiple of the 2 IMPALA actors"):
        TrainConfig(agent="impala", num_envs=3, agent_config={"actors": 2})  # before any run dir or Ray
    assert not ray.is_initialized()


def _train(tmp_path: Path, *args: str) -> dict[int, str]:
    """Run ``kgm3po train`` to the end, watching its process tree; returns the Ray processes it started."""
    cmd = [sys.executable, "-m", "kgm3po.cli.main", "train", "--agent", "impala", "--obs", "camera+kg", *args]
    err = tmp_path / "stderr.txt"
    with err.open("w") as f:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=f)
        seen: dict[int, str] = {}
        deadline = time.time() + 600
        while proc.poll() is None and time.time() < deadline:
            seen.update(descendants(proc.pid, ray_only=True))
            time.sleep(0.2)
        proc.wait(timeout=60)
    assert proc.returncode == 0, err.read_text()[-3000:]
    assert seen, "the run started no Ray process"
    return seen


def test_cli_trains_resumes_and_leaves_no_ray_processes(tmp_path: Path):
    run = tmp_path / "impala"
    common = [
        "--num-envs",
        "2",
        "--set",
        "actors=2",
        "--set",
        "rollout=8",
        "--checkpoint-every",
        "32",
        "--eval-every",
        "32",
        "--eval-episodes",
        "1",
        "--final-eval-episodes",
        "1",
        "--no-video",
        "--update-threads",
        "1",
        "--out",
        str(run),
    ]
    started = _train(tmp_path, "--steps", "64", *common)
    for name in ("config.json", "metrics.csv", "eval.json"):
        assert (run / name).is_file(), name
    assert sorted(p.name for p in (run / "checkpoints").glob("ckpt_*.pt")) == [
        "ckpt_0000000032.pt",
        "ckpt_0000000064.pt",
    ]
    assert json.loads((run / "eval.json").read_text())["step"] == 64
    _assert_gone(started)
    started = _train(tmp_path, "--steps", "96", "--resume", *common)
    summary = json.loads((run / "eval.json").read_text())
    assert summary["step"] == 96 and summary["resumed_from"] == [64]
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [r["step"] for r in rows] == ["32", "64", "80", "96"]
    _assert_gone(started)


@pytest.mark.slow
def test_ctrl_c_during_training_leaves_no_ray_processes(tmp_path: Path):
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "kgm3po.cli.main", "train", "--agent", "impala", "--num-envs", "2"]
    cmd += ["--set", "rollout=8", "--steps", "1000000", "--no-video", "--update-threads", "1", "--out", str(run)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not list((run / "tensorboard").glob("*")):
        time.sleep(0.5)
    time.sleep(3)  # a few updates with the actors running
    assert proc.poll() is None, proc.stderr.read()[-2000:] if proc.stderr else ""
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the whole foreground group, Ray's processes included
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "KeyboardInterrupt" in err
    left = ray_procs_of_session(proc.pid)  # the run's own session: nothing of it may be left
    _assert_gone(left)
