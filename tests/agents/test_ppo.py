"""PPO: the RL loss reaches the GNN, the stored log-probability matches the update's, observation
normalisation, multi-task one-hot, state round trip, and the policy gradient points the right way."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import kgm3po  # noqa: F401  (registers the scene-graph observation extension)
from kgm3po.agents import make_agent
from kgm3po.agents.rollout import Rollout
from kgm3po.envs.registry import make_env
from kgm3po.envs.vector import make_vector_env
from kgm3po.models import obs_to_torch


def _rollout(agent, venv, T: int) -> Rollout:
    obs, _ = venv.reset(seed=0)
    ro = Rollout(T, obs, 7)
    for _ in range(T):
        a, extras = agent.act(obs_to_torch(obs))
        nxt, r, te, tr, info = venv.step(a)
        ro.add(obs, a, extras, r, te, tr, nxt, info.get("final_obs"), info.get("_final_obs"))
        obs = nxt
    return ro


@pytest.fixture(scope="module")
def kg_venv():
    venv = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=0, obs_mode="camera+kg")
    yield venv
    venv.close()


def test_one_update_moves_the_gnn_and_the_first_ratio_is_one(kg_venv):
    torch.manual_seed(0)
    agent = make_agent("ppo", kg_venv.single_observation_space, 7, 5, {"rollout": 6, "epochs": 1, "minibatches": 1})
    gnn = agent.model.encoder.graph
    before = {n: p.detach().clone() for n, p in gnn.named_parameters()}
    ro = _rollout(agent, kg_venv, 6)
    grads: dict[str, float] = {}
    hooks = [
        p.register_hook(lambda g, n=n: grads.__setitem__(n, g.abs().sum().item())) for n, p in gnn.named_parameters()
    ]
    metrics = agent.update(ro)
    for h in hooks:
        h.remove()
    assert set(grads) == set(before) and all(g > 0 for g in grads.values())
    assert all(not torch.equal(p, before[n]) for n, p in gnn.named_parameters())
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
