"""PPO: the RL loss reaches the GNN, the stored log-probability matches the update's, observation
normalisation, multi-task one-hot, state round trip, and the policy gradient points the right way."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

import kgm3po  # noqa: F401  (registers the scene-graph observation extension)
from kgm3po.agents import make_agent
from kgm3po.agents.rollout import Rollout
from kgm3po.envs.registry import make_env
from kgm3po.models import obs_to_torch
from tests.agents.helpers import collect, gradient_reach


def test_one_update_moves_the_gnn_and_the_first_ratio_is_one(kg_venv):
    torch.manual_seed(0)
    agent = make_agent("ppo", kg_venv.single_observation_space, 7, 5, {"rollout": 6, "epochs": 1, "minibatches": 1})
    ro = collect(agent, kg_venv, 6)
    metrics: dict = {}
    no_grad, unchanged = gradient_reach(agent.model.encoder.graph, lambda: metrics.update(agent.update(ro)))
    assert not no_grad and not unchanged, (no_grad, unchanged)
    # one minibatch of one epoch: the ratio is evaluated before the step, so it is exactly 1
    assert abs(metrics["approx_kl"]) < 1e-6 and metrics["clip_frac"] == 0.0
    proprio = ro.obs["proprio"].reshape(-1, ro.obs["proprio"].shape[-1])
    assert torch.allclose(agent.model.norm.mean, proprio.mean(0), atol=1e-4)


def test_state_round_trip_and_task_one_hot():
    env = make_env("pick-cube", "franka", obs_mode="camera")
    obs, _ = env.reset(seed=1)
    a = make_agent("ppo", env.observation_space, 7, 5, {"hidden": 32})
    b = make_agent("ppo", env.observation_space, 7, 5, {"hidden": 32})
    b.load_state_dict(a.state_dict())
    t = obs_to_torch(obs, add_batch_dim=True)
    assert np.array_equal(a.act(t, deterministic=True)[0], b.act(t, deterministic=True)[0])
    other = {**t, "task_id": torch.roll(t["task_id"], 1, dims=-1)}
    assert not torch.equal(a.model.features(t), a.model.features(other))
    env.close()


def test_policy_gradient_moves_the_mean_towards_higher_reward():
    """A one-step bandit on real observation shapes: reward -|a - 0.5|^2 per dimension."""
    torch.manual_seed(0)
    env = make_env("pick-cube", "franka", obs_mode="state")
    space: gym.spaces.Dict = env.observation_space
    obs, _ = env.reset(seed=0)
    env.close()
    N, T = 16, 8
    batch = {k: np.repeat(v[None], N, 0) for k, v in obs.items()}
    agent = make_agent(
        "ppo", space, 7, 5, {"rollout": T, "epochs": 4, "minibatches": 2, "anneal_lr": False, "lr": 3e-3}
    )
    target = 0.5
    start = agent.act(obs_to_torch(batch), deterministic=True)[0].mean()
    for _ in range(15):
        ro = Rollout(T, batch, 7)
        for _ in range(T):
            a, extras = agent.act(obs_to_torch(batch))
            r = -((a - target) ** 2).sum(-1)
            done = np.ones(N, bool)
            ro.add(batch, a, extras, r, done, ~done, batch, None, None)
        agent.update(ro)
    end = agent.act(obs_to_torch(batch), deterministic=True)[0].mean()
    assert abs(end - target) < 0.5 * abs(start - target)
