"""DreamerV3: warm-up, replay streams with reset steps, the world-model loss reaches the GNN and only it trains
the encoder, per-env filtering, checkpoints, the task one-hot, both actor gradients, config errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kgm3po.agents import agent_config, make_agent
from kgm3po.agents.dreamerv3 import DreamerV3Config
from kgm3po.models import obs_to_torch
from kgm3po.settings import SettingError
from kgm3po.train.collect import RolloutStepper
from tests.agents.helpers import collect, gradient_reach

FAST = {"size": "tiny", "rollout": 4, "batch_size": 2, "seq_len": 4, "learning_starts": 8, "train_ratio": 2.0}
"""Tiny overrides: 2 envs x 4 steps = 8 env steps per update round, 2 x 4 replayed steps per update."""


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


def test_warmup_then_updates_at_the_train_ratio(venv):
    agent = make_agent("dreamerv3", venv.single_observation_space, 7, 6, {**FAST, "learning_starts": 16})
    obs = obs_to_torch(venv.reset(seed=0)[0])
    a, extras = agent.act(obs, rng=np.random.default_rng(3))
    assert extras == {} and np.array_equal(a, np.random.default_rng(3).uniform(-1, 1, (2, 7)))
    stepper, rng = RolloutStepper(venv, seed=0), np.random.default_rng(0)
    counts = [int(agent.update(stepper.run(agent, 4, rng)[0])["updates"]) for _ in range(4)]
    # learning from the 2nd round (>= 16 steps stored); 2 x 8 / 8 = 2 updates per round
    assert counts == [0, 2, 4, 6] and not agent.warming_up
    m = agent.update(stepper.run(agent, 4, rng)[0])
    for key in ("loss_model_reco", "loss_model_reward", "loss_model_dynamic", "loss_actor", "loss_value"):
        assert np.isfinite(m[key]), key
    b, _ = agent.act(obs, rng=rng)
    assert np.abs(b).max() <= 1.0 and not np.allclose(a, b)


def test_replay_streams_mark_episode_starts_and_keep_step_order(venv):
    agent = make_agent("dreamerv3", venv.single_observation_space, 7, 6, {**FAST, "seq_len": 3})
    stepper, rng = RolloutStepper(venv, seed=0), np.random.default_rng(0)
    ro = stepper.run(agent, 4, rng)[0]
    ro.truncated[1, 0] = 1.0  # env 0's episode "ends" after its 2nd step: a reset step follows
    agent.store(ro)
    s = agent.buffer.storage[: len(agent.buffer)]
    assert len(agent.buffer) == 2 + 8 + 1  # two first observations, 8 transitions, one reset of env 0
    env0 = s[s["stream"] == 0]
    env0 = env0[env0["step"].argsort()]
    assert env0["is_init"].squeeze(-1).tolist() == [True, False, False, True, False, False]
    assert env0["action"][0].abs().sum() == 0 and env0["action"][3].abs().sum() == 0  # a reset has no action
    assert torch.equal(env0["obs"]["proprio"][0], ro.obs["proprio"][0, 0])  # the first observation itself
    assert torch.equal(env0["obs"]["proprio"][1], ro.next_obs["proprio"][0, 0])
    batch = agent.buffer.sample().reshape(-1, 3)
    assert (batch["stream"] == batch["stream"][:, :1]).all()
    assert (batch["step"] == batch["step"][:, :1] + torch.arange(3)).all()


def test_world_model_loss_reaches_every_gnn_parameter_and_nothing_else_trains_the_encoder(kg_venv):
    agent = make_agent("dreamerv3", kg_venv.single_observation_space, 7, 6, {**FAST, "train_ratio": 1.0})
    gnn = agent.encoder.graph
    assert gnn is not None and ("nodes", True) in agent.targets
    ro = collect(agent, kg_venv, 4, np.random.default_rng(0))
    no_grad, unchanged = gradient_reach(gnn, lambda: agent.update(ro))
    assert agent.updates == 1
    assert not no_grad, f"GNN parameters without gradient: {sorted(no_grad)}"
    assert not unchanged, f"GNN parameters not updated: {sorted(unchanged)}"
    enc = {id(p) for p in agent.encoder.parameters()}
    for opt in (agent.actor_optim, agent.critic_optim):
        assert not enc & {id(p) for g in opt.param_groups for p in g["params"]}
    # the actor and value losses alone give the encoder and the world model no gradient
    out = agent.loss(agent.batch())
    for p in agent.model_params:
        p.grad = None
    (out["loss_actor"].sum() + out["loss_value"].sum()).backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in agent.model_params)
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in agent.actor.parameters())


def test_filter_state_is_per_env_and_restarts_with_an_episode(venv):
    agent = make_agent("dreamerv3", venv.single_observation_space, 7, 6, FAST)
    obs = obs_to_torch(venv.reset(seed=0)[0])
    agent.act(obs)
    first = {k: v.clone() for k, v in agent._filters[2].items()}
    agent.act(obs)
    second = agent._filters[2]
    assert not torch.allclose(first["belief"], second["belief"])  # the belief carries the history
    agent.episodes_ended(np.array([True, False]))
    assert agent._filters[2]["first"].tolist() == [True, False]
    agent.act(obs)  # env 0 restarts from zero: the same belief as at its first step
    assert torch.allclose(agent._filters[2]["belief"][0], first["belief"][0], atol=1e-6)
    assert not torch.allclose(agent._filters[2]["belief"][1], first["belief"][1])


def test_state_dict_round_trip(venv):
    cfg = {**FAST, "learning_starts": 16}
    agent = make_agent("dreamerv3", venv.single_observation_space, 7, 6, cfg)
    stepper, rng = RolloutStepper(venv, seed=0), np.random.default_rng(0)
    for _ in range(3):
        agent.update(stepper.run(agent, 4, rng)[0])
    other = make_agent("dreamerv3", venv.single_observation_space, 7, 6, cfg)
    other.load_state_dict(agent.state_dict())
    assert other.updates == agent.updates == 4 and other.env_steps == 24 and len(other.buffer) == 0
    obs = obs_to_torch(venv.reset(seed=0)[0])
    for a in (agent, other):
        a.episodes_ended(np.ones(2, dtype=bool))
    torch.manual_seed(1)
    x = agent.act(obs, deterministic=True)[0]
    torch.manual_seed(1)
    assert np.allclose(x, other.act(obs, deterministic=True)[0], atol=1e-5)
    m = other.update(stepper.run(other, 4, rng)[0])  # replay not checkpointed: refill before updating
    assert m["updates"] == 4.0 and m["buffer_size"] == 10.0


def test_the_task_one_hot_enters_the_embedding(venv):
    agent = make_agent("dreamerv3", venv.single_observation_space, 7, 6, FAST)
    obs = obs_to_torch(venv.reset(seed=0)[0])
    other = {**obs, "task_id": torch.roll(obs["task_id"], 1, dims=-1)}
    assert not torch.allclose(agent.embed(obs), agent.embed(other))


def test_privileged_state_regime_decodes_the_state():
    from kgm3po.envs.vector import make_vector_env

    v = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=0, obs_mode="state")
    try:
        agent = make_agent("dreamerv3", v.single_observation_space, 7, 6, FAST)
        m = agent.update(collect(agent, v, 4, np.random.default_rng(0)))
    finally:
        v.close()
    assert agent.targets[0] == ("state", True) and m["updates"] == 2 and np.isfinite(m["loss_model_reco"])


def test_config_validation():
    with pytest.raises(ValueError, match="capacity 10 must be >= learning_starts and seq_len"):
        DreamerV3Config(capacity=10, learning_starts=100)
    with pytest.raises(SettingError, match="size"):
        agent_config("dreamerv3", {"size": "huge"})
    with pytest.raises(SettingError, match="seq_len = 1 is out of range"):
        agent_config("dreamerv3", {"seq_len": 1})


@pytest.mark.parametrize("grad", ["backprop", "reinforce"])
def test_either_actor_gradient_trains_the_actor(venv, grad: str):
    agent = make_agent("dreamerv3", venv.single_observation_space, 7, 6, {**FAST, "actor_grad": grad})
    assert agent.loss.actor_loss.use_reinforce == (grad == "reinforce")
    stepper, rng = RolloutStepper(venv, seed=0), np.random.default_rng(0)
    before = [p.detach().clone() for p in agent.actor.parameters()]
    for _ in range(2):
        m = agent.update(stepper.run(agent, 4, rng)[0])
    assert m["updates"] >= 2 and np.isfinite(m["loss_actor"])
    assert any(not torch.equal(a, p) for a, p in zip(before, agent.actor.parameters(), strict=True))
    with pytest.raises(SettingError, match="actor_grad"):
        agent_config("dreamerv3", {"actor_grad": "evolution"})
