"""TD-MPC2: warm-up, sub-trajectory replay within episodes, the model losses reach the GNN and the policy loss
does not, MPPI finds a rewarded action and warm-starts per env, targets, checkpoints, tasks, config errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kgm3po.agents import make_agent
from kgm3po.agents.planner import mppi
from kgm3po.agents.tdmpc2 import TDMPC2Config
from kgm3po.models import obs_to_torch
from kgm3po.settings import SettingError
from kgm3po.train.collect import RolloutStepper
from tests.agents.helpers import collect, gradient_reach

FAST = {"size": "tiny", "rollout": 4, "batch_size": 4, "learning_starts": 8, "capacity": 256, "utd": 0.25}
"""Tiny overrides: 2 envs x 4 steps = 8 transitions per update, the warm-up over after the first."""


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


def test_warmup_is_uniform_random_then_mppi_acts_and_learns(venv):
    agent = make_agent("tdmpc2", venv.single_observation_space, 7, 6, FAST)
    obs = obs_to_torch(venv.reset(seed=0)[0])
    a1, extras = agent.act(obs, rng=np.random.default_rng(3))
    assert extras == {} and np.array_equal(a1, np.random.default_rng(3).uniform(-1, 1, (2, 7)))
    assert agent.plan_s == 0.0
    m = agent.update(collect(agent, venv, 4, np.random.default_rng(0)))
    assert m["grad_steps"] == 2 and not agent.warming_up  # 0.25 x 8 transitions
    for key in ("consistency_loss", "reward_loss", "value_loss", "pi_loss", "grad_norm", "q_mean"):
        assert np.isfinite(m[key]), key
    a2, _ = agent.act(obs, rng=np.random.default_rng(3))
    assert agent.plan_s > 0 and a2.shape == (2, 7) and np.abs(a2).max() <= 1.0
    assert not np.allclose(a2, a1)


def test_replay_slices_are_consecutive_steps_of_one_episode(venv):
    """Sub-trajectories never cross an episode end, and next_obs[t] is obs[t + 1] inside them."""
    agent = make_agent("tdmpc2", venv.single_observation_space, 7, 6, {**FAST, "plan.horizon": 3})
    stepper, rng = RolloutStepper(venv, seed=0), np.random.default_rng(0)
    ro = stepper.run(agent, 4, rng)[0]
    ro.truncated[1, 0] = 1.0  # env 0's episode "ends" after its 2nd step: its steps 0-1 are too short to sample
    agent.store(ro)
    agent.store(stepper.run(agent, 4, rng)[0])  # the next rollout continues the same episodes
    for _ in range(10):
        batch = agent.buffer.sample().reshape(-1, 3)
        ep, step = batch["episode"], batch["step"]
        assert (ep == ep[:, :1]).all() and (step == step[:, :1] + torch.arange(3)).all()
        assert torch.equal(batch["next_obs"]["proprio"][:, :-1], batch["obs"]["proprio"][:, 1:])
    first = agent.sample()
    assert first[1]["proprio"].shape[0] == 3 * agent.cfg.batch_size and first[2].shape == (3, 4, 7)


def test_model_losses_reach_every_gnn_parameter_and_the_policy_loss_no_encoder(kg_venv):
    agent = make_agent("tdmpc2", kg_venv.single_observation_space, 7, 6, {**FAST, "utd": 0.125})
    gnn = agent.model.obs_encoder.graph
    assert gnn is not None
    ro = collect(agent, kg_venv, 4, np.random.default_rng(0))
    no_grad, unchanged = gradient_reach(gnn, lambda: agent.update(ro))
    assert agent.grad_steps == 1
    assert not no_grad, f"GNN parameters without gradient: {sorted(no_grad)}"
    assert not unchanged, f"GNN parameters not updated: {sorted(unchanged)}"
    # the policy step moves the policy only
    frozen = [*agent.model.obs_encoder.parameters(), *agent.model.h.parameters(), *agent.model.Qs.parameters()]
    before = [p.clone() for p in frozen]
    pi_before = [p.clone() for p in agent.model.pi_net.parameters()]
    z, e = agent.model.encode(agent.sample()[0])
    agent.policy_step(z.detach().unsqueeze(0).repeat(4, 1, 1), e.detach())
    assert all(torch.equal(p, q) for p, q in zip(frozen, before, strict=True))
    assert not all(torch.equal(p, q) for p, q in zip(agent.model.pi_net.parameters(), pi_before, strict=True))
    # and the model optimiser never holds the policy's parameters
    held = {id(p) for g in agent.optim.param_groups for p in g["params"]}
    assert not held & {id(p) for p in agent.model.pi_net.parameters()}
    assert not held & {id(p) for p in agent.model.Qs_target.parameters()}


def test_target_q_heads_follow_by_polyak(venv):
    agent = make_agent("tdmpc2", venv.single_observation_space, 7, 6, {**FAST, "tau": 0.5, "utd": 0.125})
    online, target = agent.model.Qs.parameters, agent.model.Qs_target.parameters
    assert all(torch.equal(p, q) for p, q in zip(online(), target(), strict=True))
    target_before = [p.clone() for p in target()]
    agent.update(collect(agent, venv, 4, np.random.default_rng(0)))
    moved = list(zip(online(), target(), target_before, strict=True))
    assert any(not torch.equal(q, t) for _, q, t in moved)
    for p, q, t in moved:  # target = t + 0.5 (p - t)
        assert torch.allclose(q, t + 0.5 * (p.detach() - t), atol=1e-6)


def test_mppi_finds_the_rewarded_action_and_warm_starts_per_env(venv):
    agent = make_agent(
        "tdmpc2",
        venv.single_observation_space,
        7,
        6,
        {**FAST, "plan.iterations": 6, "plan.samples": 256, "plan.elites": 32},
    )
    m = agent.model
    goal = torch.tensor([0.5, -0.5, 0.25, 0.0, -0.25, 0.75, -0.75])
    m.reward = lambda z, a, e: -((a - goal) ** 2).sum(-1)
    m.q = lambda z, a, e, how, target=False: torch.zeros(len(z))
    z, e = m.encode(obs_to_torch(venv.reset(seed=0)[0]))
    cfg = agent.cfg.plan
    action, mean = mppi(m, z, e, cfg, 0.95)
    assert mean.shape == (2, cfg.horizon, 7)
    assert (action - goal).abs().max() < 0.2, action  # uniform guesses would miss by ~0.5 per dimension
    # warm start: each env's previous mean, shifted by one step
    agent.env_steps = agent.cfg.learning_starts
    obs = obs_to_torch(venv.reset(seed=0)[0])
    agent.act(obs)
    plans = agent._plans[2].clone()
    assert plans.abs().sum() > 0
    agent.episodes_ended(np.array([True, False]))
    assert agent._plans[2][0].abs().sum() == 0 and torch.equal(agent._plans[2][1], plans[1])


def test_state_dict_round_trip(venv):
    cfg = {**FAST, "learning_starts": 16}
    agent = make_agent("tdmpc2", venv.single_observation_space, 7, 6, cfg)
    for seed in (0, 1):
        agent.update(collect(agent, venv, 4, np.random.default_rng(0), seed=seed))
    other = make_agent("tdmpc2", venv.single_observation_space, 7, 6, cfg)
    other.load_state_dict(agent.state_dict())
    for (n, p), q in zip(agent.model.state_dict().items(), other.model.state_dict().values(), strict=True):
        assert torch.equal(p, q), n
    assert other.env_steps == 16 and other.grad_steps == agent.grad_steps == 2 and not other.warming_up
    assert len(other.buffer) == 0  # replay is not checkpointed: no gradient step until it refills
    m = other.update(collect(other, venv, 4, np.random.default_rng(0)))
    assert m["grad_steps"] == agent.grad_steps and m["buffer_size"] == 8.0
    obs = obs_to_torch(venv.reset(seed=0)[0])
    for a in (agent, other):  # fresh episodes: no warm start
        a.episodes_ended(np.ones(2, dtype=bool))
    torch.manual_seed(1)
    a = agent.act(obs, deterministic=True)[0]
    torch.manual_seed(1)
    assert np.allclose(a, other.act(obs, deterministic=True)[0], atol=1e-5)


def test_task_embedding_conditions_the_latent(venv):
    agent = make_agent("tdmpc2", venv.single_observation_space, 7, 6, FAST)
    obs = obs_to_torch(venv.reset(seed=0)[0])
    other = {**obs, "task_id": torch.roll(obs["task_id"], 1, dims=-1)}
    assert not torch.allclose(agent.model.encode(obs)[0], agent.model.encode(other)[0])


def test_privileged_state_regime_learns():
    from kgm3po.envs.vector import make_vector_env

    v = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=0, obs_mode="state")
    try:
        agent = make_agent("tdmpc2", v.single_observation_space, 7, 6, FAST)
        m = agent.update(collect(agent, v, 4, np.random.default_rng(0)))
    finally:
        v.close()
    assert agent.view == "state" and m["grad_steps"] == 2 and np.isfinite(m["value_loss"])


def test_config_validation():
    with pytest.raises(ValueError, match="capacity 10 must be >= learning_starts 100"):
        TDMPC2Config(capacity=10, learning_starts=100)
    with pytest.raises(SettingError, match="size"):
        from kgm3po.agents import agent_config

        agent_config("tdmpc2", {"size": "huge"})
    with pytest.raises(ValueError, match=r"plan\.elites"):
        agent_config("tdmpc2", {"plan.elites": 100})
