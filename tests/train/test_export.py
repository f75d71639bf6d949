"""``export_policy``: the weights a committed result keeps, and that they act as the checkpoint does."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from kgm3po.envs import make_env
from kgm3po.eval.agent import evaluate_agent
from kgm3po.models import obs_to_torch
from kgm3po.train.checkpoint import load_checkpoint
from kgm3po.train.trainer import POLICY_NAME, TrainConfig, export_policy, load_run, train


def test_a_world_model_agent_exports_only_what_acts_and_acts_the_same(tmp_path: Path):
    agent_config = {"learning_starts": 16, "batch_size": 2, "seq_len": 8, "size": "tiny", "rollout": 8}
    cfg = TrainConfig(
        agent="dreamerv3", obs="state", steps=48, num_envs=2, workers=0, eval_every=1000, eval_episodes=1,
        final_eval_episodes=1, checkpoint_every=16, video=False, update_threads=1, overlap=False,
        agent_config=agent_config,
    )  # fmt: skip
    run = train(cfg, out=tmp_path / "run", progress=False)
    cell = tmp_path / "cell"  # what a committed grid cell holds: the config and the exported weights
    cell.mkdir()
    (cell / "config.json").write_text((run / "config.json").read_text())
    export_policy(run, cell / POLICY_NAME)

    kept = load_checkpoint(cell / POLICY_NAME, ("agent",))["agent"]["loss"]
    _, full = load_run(run)
    assert 0 < len(kept) < len(full.state_dict()["loss"])  # the decoder, heads and critics are left out
    assert not any("value" in name for name in kept)

    _, exported = load_run(cell)
    env = make_env(cfg.tasks[0], cfg.robot, obs_mode=cfg.obs, **cfg.env_settings)
    obs, _ = env.reset(seed=3)
    for t in range(5):  # the RSSM samples its latent: the same torch seed for both
        o = obs_to_torch(obs, add_batch_dim=True)
        torch.manual_seed(t)
        a, _ = full.act(o, deterministic=True)
        torch.manual_seed(t)
        b, _ = exported.act(o, deterministic=True)
        np.testing.assert_array_equal(a, b)
        obs, *_ = env.step(a[0])
    env.close()

    # the RSSM samples its latent even for the deterministic policy: an evaluation still repeats exactly, and
    # leaves the caller's torch stream where it was
    state = torch.random.get_rng_state()
    first, second = (evaluate_agent(exported, cfg.tasks[0], cfg.robot, 2, cfg.obs, cfg.env_settings) for _ in "ab")
    assert first == second
    assert torch.equal(torch.random.get_rng_state(), state)
