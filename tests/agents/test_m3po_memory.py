"""M3PO with a GRU memory (``memory=gru``): reset at episode starts, gradients through the sequence, state
that a checkpoint carries, and an update that moves the GRU."""

from __future__ import annotations

import numpy as np
import torch

from kgm3po.agents import make_agent
from kgm3po.models import obs_to_torch
from tests.agents.helpers import collect, gradient_reach

GRU = {"memory": "gru", "memory_dim": 16, "rollout": 6, "epochs": 1, "minibatches": 1, "planner": False}


def _agent(venv, name: str = "m3po"):
    torch.manual_seed(0)
    return make_agent(name, venv.single_observation_space, 7, 5, GRU)


def test_the_memory_carries_between_steps_and_restarts_with_an_episode(venv):
    agent = _agent(venv)
    obs = obs_to_torch(venv.reset(seed=0)[0])
    _, first = agent.act(obs, deterministic=True)
    assert torch.equal(first["memory_in"], torch.zeros(2, 16)) and first["memory_out"].abs().sum() > 0
    _, second = agent.act(obs, deterministic=True)
    assert torch.equal(second["memory_in"], first["memory_out"])  # carried
    agent.episodes_ended(np.array([True, False]))
    _, third = agent.act(obs, deterministic=True)
    assert torch.equal(third["memory_in"][0], torch.zeros(16))  # env 0 started a new episode
    assert torch.equal(third["memory_in"][1], second["memory_out"][1])


def test_gradients_reach_earlier_steps_within_an_episode_and_stop_at_its_start(venv):
    agent = _agent(venv)
    ro = collect(agent, venv, 6)
    obs = ro.obs
    m0 = torch.randn(2, 16, requires_grad=True)
    no_start = torch.zeros(6, 2)
    z, _, _ = agent.model.encode_sequence(obs, m0, no_start)
    (g,) = torch.autograd.grad(z[-1].sum(), m0)
    assert (g.abs().sum(-1) > 0).all()  # the last step's latent depends on the memory five steps back
    start = no_start.clone()
    start[3, 0] = 1.0  # env 0 starts an episode at step 3
    z, _, _ = agent.model.encode_sequence(obs, m0, start)
    (g,) = torch.autograd.grad(z[-1].sum(), m0)
    assert g[0].abs().sum() == 0 and g[1].abs().sum() > 0


def test_a_restored_agent_continues_mid_episode_exactly(venv):
    agent = _agent(venv)
    obs = obs_to_torch(venv.reset(seed=0)[0])
    for _ in range(3):
        agent.act(obs, deterministic=True)
    state = agent.state_dict()
    twin = _agent(venv)
    twin.load_state_dict(state)
    a, x = agent.act(obs, deterministic=True)
    b, y = twin.act(obs, deterministic=True)
    assert np.array_equal(a, b) and torch.equal(x["memory_in"], y["memory_in"])
    assert x["memory_in"].abs().sum() > 0


def test_an_update_trains_the_memory_on_graph_observations(kg_venv):
    agent = _agent(kg_venv, "kg-m3po")
    ro = collect(agent, kg_venv, 6)
    metrics: dict = {}
    no_grad, unchanged = gradient_reach(agent.model.memory, lambda: metrics.update(agent.update(ro)))
    assert np.isfinite(metrics["policy_loss"]) and np.isfinite(metrics["consistency_loss"])
    assert not no_grad and not unchanged
