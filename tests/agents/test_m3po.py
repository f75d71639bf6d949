"""M3PO / KG-M3PO: the RL and world-model losses reach the GNN, switches, planner, two-hot, GAE."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kgm3po.agents import make_agent
from kgm3po.agents.common import TwoHot, gaussian_log_prob
from kgm3po.agents.m3po import M3POConfig
from kgm3po.agents.planner import PlannerConfig, mppi
from kgm3po.agents.returns import gae
from kgm3po.models import obs_to_torch
from tests.agents.helpers import collect, gradient_reach


def test_one_update_moves_the_gnn(kg_venv):
    torch.manual_seed(0)
    agent = make_agent("kg-m3po", kg_venv.single_observation_space, 7, 5, {"rollout": 6, "epochs": 1, "minibatches": 1})
    gnn = agent.model.obs_encoder.graph
    ro = collect(agent, kg_venv, 6)
    metrics: dict = {}
    no_grad, unchanged = gradient_reach(gnn, lambda: metrics.update(agent.update(ro)))
    assert np.isfinite(metrics["policy_loss"]) and "consistency_loss" in metrics
    assert not no_grad, f"GNN parameters without gradient: {no_grad}"
    assert not unchanged, f"GNN parameters not moved: {unchanged}"


def test_a_frozen_gnn_stays_at_its_initialisation_while_the_rest_learns(kg_venv, venv):
    torch.manual_seed(0)
    agent = make_agent(
        "kg-m3po",
        kg_venv.single_observation_space,
        7,
        5,
        {"rollout": 6, "epochs": 1, "minibatches": 1, "freeze_gnn": True},
    )
    enc = agent.model.obs_encoder
    gnn0 = {n: p.detach().clone() for n, p in enc.graph.named_parameters()}
    wk0 = {n: p.detach().clone() for n, p in enc.w_knowledge.named_parameters()}
    agent.update(collect(agent, kg_venv, 6))
    assert all(torch.equal(p, gnn0[n]) for n, p in enc.graph.named_parameters())
    assert not all(torch.equal(p, wk0[n]) for n, p in enc.w_knowledge.named_parameters())  # W_K still learns
    with pytest.raises(ValueError, match="freeze_gnn needs a graph observation"):
        make_agent("m3po", venv.single_observation_space, 7, 5, {"freeze_gnn": True})


def test_switches_and_schedules(kg_venv):
    space = kg_venv.single_observation_space
    off = make_agent(
        "kg-m3po", space, 7, 5, {"planner": False, "bonus": False, "world_model_loss": False, "rollout": 4}
    )
    assert off.p_plan == 0.0 and off.beta == 0.0
    m = off.update(collect(off, kg_venv, 4))
    assert "consistency_loss" not in m and m["beta"] == 0.0
    on = make_agent("kg-m3po", space, 7, 5)
    assert on.p_plan == M3POConfig().p_plan_start and on.beta == M3POConfig().beta_start
    on.progress = M3POConfig().p_plan_fraction / 2
    assert 0 < on.p_plan < M3POConfig().p_plan_start
    on.progress = min(1.0, 1.5 * max(M3POConfig().p_plan_fraction, M3POConfig().beta_fraction))
    assert on.p_plan == 0.0 and on.beta == 0.0
    with pytest.raises(ValueError, match="unknown kg-m3po setting"):
        make_agent("kg-m3po", space, 7, 5, {"planer": False})


def test_the_gripper_std_floor_holds_only_the_gripper_entry_and_is_off_by_default(venv):
    space = venv.single_observation_space
    torch.manual_seed(0)
    plain = make_agent("m3po", space, 7, 5)
    torch.manual_seed(0)
    floored = make_agent("m3po", space, 7, 5, {"gripper_std_min": 0.5})
    obs = obs_to_torch(venv.reset(seed=0)[0])
    with torch.no_grad():
        floored.model.log_std.fill_(-2.0)  # learned far below the floor on every entry
        plain.model.log_std.fill_(-2.0)
        _, free = plain.model.policy(*plain.model.encode(obs))
        _, held = floored.model.policy(*floored.model.encode(obs))
    assert torch.allclose(free, torch.full_like(free, -2.0))
    assert torch.allclose(held[:, :6], free[:, :6]) and torch.allclose(held[:, 6], torch.log(torch.tensor(0.5)))
    with pytest.raises(ValueError, match="gripper_std_min"):
        make_agent("m3po", space, 7, 5, {"gripper_std_min": -0.1})


def test_a_state_std_starts_at_the_shared_one_then_varies_by_state_and_learns(venv):
    space = venv.single_observation_space
    torch.manual_seed(0)
    plain = make_agent("m3po", space, 7, 5, {"size": "tiny"})
    assert plain.model.sigma is None  # off by default: no head, the same initial weights as before
    torch.manual_seed(0)
    agent = make_agent("m3po", space, 7, 5, {"size": "tiny", "policy_std": "state", "gripper_std_min": 0.5})
    obs = obs_to_torch(venv.reset(seed=0)[0])
    z, e = agent.model.encode(obs)
    mean, log_std = agent.model.policy(z, e)
    start = agent.model.log_std.clamp(-5.0, 1.0).detach().clone()
    start[6] = max(float(start[6]), float(np.log(0.5)))  # the floor still holds the gripper entry
    assert torch.allclose(log_std, start.expand_as(mean))
    loss = log_std.sum()
    loss.backward()
    assert agent.model.sigma[-1].weight.grad.abs().sum() > 0  # the head gets the policy's gradient
    with torch.no_grad():
        agent.model.sigma[-1].weight.normal_(0.0, 1.0)
        agent.model.sigma[-1].bias.fill_(-3.0)
        _, log_std = agent.model.policy(z, e)
    assert not torch.allclose(log_std[0, :6], log_std[1, :6])  # two envs' states, two spreads
    assert torch.all(log_std[:, 6] >= np.log(0.5) - 1e-6)
    with pytest.raises(ValueError, match="policy_std"):
        make_agent("m3po", space, 7, 5, {"policy_std": "per-env"})


def test_the_mean_penalty_pulls_a_saturated_policy_mean_back_and_is_off_by_default(venv):
    """With ``mean_reg`` the update shrinks policy-mean logits driven deep into the tanh's flat tails, where
    the policy gradient alone barely moves them; at 0 the update logs nothing new and adds no loss."""
    settings = {"size": "tiny", "rollout": 4, "epochs": 2, "minibatches": 1, "planner": False, "bonus": False}
    torch.manual_seed(0)
    ro = collect(make_agent("m3po", venv.single_observation_space, 7, 5, settings), venv, 4)
    obs = obs_to_torch(venv.reset(seed=1)[0])
    after = {}
    for reg in (0.0, 1.0):
        torch.manual_seed(0)
        agent = make_agent("m3po", venv.single_observation_space, 7, 5, {**settings, "mean_reg": reg})
        with torch.no_grad():
            agent.model.mu[-1].bias.fill_(4.0)  # every entry's mean at tanh(4) = 0.9993
        parts = agent.update(ro)
        assert ("mean_logit_abs_max" in parts) == (reg > 0)
        with torch.no_grad():
            after[reg] = agent.model.mean_logits(*agent.model.encode(obs)).mean().item()
    assert after[1.0] < after[0.0] - 1e-3 and after[0.0] > 3.9
    with pytest.raises(ValueError, match="mean_reg"):
        make_agent("m3po", venv.single_observation_space, 7, 5, {"mean_reg": -1.0})


def test_the_demonstration_term_pulls_the_policy_mean_to_the_experts_action_and_needs_its_episodes(venv):
    """With ``demo_coef`` each minibatch adds the squared distance of the policy mean to the expert's action
    on the handed-over transitions: here a gripper command of -1 the policy does not give on its own."""
    settings = {"size": "tiny", "rollout": 4, "epochs": 4, "minibatches": 1, "planner": False, "bonus": False}
    torch.manual_seed(0)
    ro = collect(make_agent("m3po", venv.single_observation_space, 7, 5, settings), venv, 4)
    obs = obs_to_torch(venv.reset(seed=1)[0])
    expert = torch.zeros(len(obs["task_id"]), 7)
    expert[:, -1] = -1.0
    gap = {}
    for coef in (0.0, 1.0):
        torch.manual_seed(0)
        demo = {"demo_coef": coef, "demo_episodes": 1 if coef else 0, "demo_batch": 8}
        agent = make_agent("m3po", venv.single_observation_space, 7, 5, {**settings, **demo})
        if coef:
            with pytest.raises(ValueError, match="no expert transitions were handed over"):
                agent.update(ro)
            agent.set_demos(obs, expert)
        parts = agent.update(ro)
        assert ("demo_loss" in parts) == (coef > 0)
        with torch.no_grad():
            mean = agent.model.policy(*agent.model.encode(obs))[0]
        gap[coef] = (mean - expert).pow(2).sum(-1).mean().item()
    assert gap[1.0] < gap[0.0] - 0.05
    held = make_agent("m3po", venv.single_observation_space, 7, 5, {**settings, **demo, "demo_coef_end": 0.25})
    held.progress = 1.0
    assert held.demo_weight == 0.25 and agent.demo_weight == pytest.approx(1.0 - agent.progress)
    with pytest.raises(ValueError, match="go together"):
        make_agent("m3po", venv.single_observation_space, 7, 5, {"demo_coef": 0.1})


def test_with_memory_the_demonstration_term_replays_whole_expert_episodes_through_the_gru(venv):
    """``memory=gru``: the expert's transitions are replayed as episodes from a zero memory, so the term needs
    their lengths, its gradient reaches the GRU, and an update pulls the sequence's policy means to the expert."""
    settings = {"size": "tiny", "rollout": 4, "epochs": 4, "minibatches": 1, "planner": False, "bonus": False}
    demo = {"memory": "gru", "demo_coef": 1.0, "demo_episodes": 1, "demo_batch": 8}
    torch.manual_seed(0)
    agent = make_agent("m3po", venv.single_observation_space, 7, 5, {**settings, **demo})
    ro = collect(agent, venv, 4)
    obs = obs_to_torch(venv.reset(seed=1)[0])  # the envs' first observations, read as one episode
    n = len(obs["task_id"])
    expert = torch.zeros(n, 7)
    expert[:, -1] = -1.0
    with pytest.raises(ValueError, match="episode lengths"):
        agent.set_demos(obs, expert)
    with pytest.raises(ValueError, match="sum to"):
        agent.set_demos(obs, expert, torch.tensor([n - 1]))
    agent.set_demos(obs, expert, torch.tensor([n]))
    agent.model.zero_grad()
    before = agent._demo_loss()
    before.backward()
    assert agent.model.memory.weight_hh.grad.abs().sum() > 0
    assert "demo_loss" in agent.update(ro)
    with torch.no_grad():
        assert agent._demo_loss().item() < before.item() - 0.05


def test_an_update_reports_the_latent_spread_and_a_collapsed_latent_reads_zero(venv):
    torch.manual_seed(0)
    settings = {"size": "tiny", "rollout": 4, "epochs": 1, "minibatches": 1, "planner": False}
    agent = make_agent("m3po", venv.single_observation_space, 7, 5, settings)
    ro = collect(agent, venv, 4)
    assert agent.update(ro)["latent_std"] > 1e-3
    with torch.no_grad():  # the latent's last layer silenced: every state maps to the same SimNorm point
        agent.model.h[-2].weight.zero_()
    assert agent.update(ro)["latent_std"] < 1e-6


@pytest.mark.parametrize("dual_clip", [0.0, 3.0])
def test_dual_clip_bounds_the_surrogate_of_tail_actions(venv, dual_clip):
    # stored log-probabilities 15 nats below the policy's: the ratios of planner-like tail actions are ~3e6
    torch.manual_seed(0)
    settings = {"size": "tiny", "rollout": 4, "epochs": 1, "minibatches": 1, "planner": False, "dual_clip": dual_clip}
    agent = make_agent("m3po", venv.single_observation_space, 7, 5, settings)
    ro = collect(agent, venv, 4)
    ro.extras["logprob"] = ro.extras["logprob"] - 15.0
    m = agent.update(ro)
    assert np.isfinite(m["policy_loss"]) and np.isfinite(m["grad_norm"])
    if dual_clip:  # |normalised advantage| <= sqrt(8) for 8 samples, so the loss is at most 3 * sqrt(8)
        assert m["policy_loss"] <= dual_clip * np.sqrt(8) + 1e-4
    else:
        assert m["policy_loss"] > 1e5


def test_planner_actions_are_bounded_and_prefer_reward(kg_venv):
    agent = make_agent("kg-m3po", kg_venv.single_observation_space, 7, 5, {"size": "tiny"})
    obs, _ = kg_venv.reset(seed=1)
    z, e = agent.model.encode(obs_to_torch(obs))
    # make the reward head pay for +x actions only, and the value head silent
    with torch.no_grad():
        head = agent.model.R[-1]
        head.weight.zero_()
        head.bias.zero_()
    target = torch.zeros(7)
    target[0] = 1.0

    def reward(z, a, e):
        return (a * target).sum(-1)

    agent.model.reward = reward
    a = mppi(agent.model, z.detach(), e.detach(), PlannerConfig(iterations=4), gamma=0.99)[0]
    assert a.shape == (2, 7) and a.abs().max() <= 1.0
    assert (a[:, 0] > 0.5).all()


def test_two_hot_round_trip():
    th = TwoHot()
    y = torch.tensor([-30.0, -1.5, 0.0, 0.3, 7.0, 100.0])
    logits = torch.log(th.target(y) + 1e-12)
    assert torch.allclose(th.value(logits), y, rtol=1e-3, atol=1e-3)


def test_gae_bootstraps_truncation_but_not_termination():
    r = torch.tensor([[1.0], [1.0]])
    v = torch.zeros(2, 1)
    nv = torch.tensor([[0.0], [4.0]])
    term = torch.tensor([[0.0], [1.0]])
    trunc = torch.zeros(2, 1)
    adv = gae(r, v, nv, term, trunc, 0.5, 1.0)
    assert torch.allclose(adv[:, 0], torch.tensor([1.5, 1.0]))  # terminated: V(s') ignored
    adv = gae(r, v, nv, trunc, torch.tensor([[0.0], [1.0]]), 0.5, 1.0)
    assert torch.allclose(adv[:, 0], torch.tensor([2.5, 3.0]))  # truncated: 1 + 0.5 * 4 at the end


def test_ratio_uses_the_unclamped_sample(venv):
    # a policy mean at the bound: about half the samples leave [-1, 1]; the env gets them clamped, the stored
    # log-probability is the one of the sample itself (as in PPO), so a fresh evaluation reproduces it
    torch.manual_seed(0)
    settings = {"size": "tiny", "rollout": 4, "planner": False, "log_std_init": 0.0}
    agent = make_agent("m3po", venv.single_observation_space, 7, 5, settings)
    obs, _ = venv.reset(seed=0)
    action, extras = agent.act(obs_to_torch(obs))
    raw = extras["raw_action"]
    assert np.abs(action).max() <= 1.0 and raw.abs().max() > 1.0
    np.testing.assert_allclose(action, raw.clamp(-1, 1).numpy(), rtol=1e-6)
    with torch.no_grad():
        z, e = agent.model.encode(obs_to_torch(obs))
        mean, log_std = agent.model.policy(z, e)
    torch.testing.assert_close(extras["logprob"], gaussian_log_prob(raw, mean, log_std))


@pytest.mark.parametrize("agent_name", ["m3po", "ppo"])
def test_a_stale_rollout_is_clipped_around_the_learners_weights(venv, agent_name):
    # a rollout acted by weights one update older than the learner's (``--overlap``): decoupled, the ratio
    # starts at 1 (centred on the weights at the update's start) and the samples carry the behaviour weights
    def lagged(decoupled: bool):
        torch.manual_seed(0)
        settings = {"rollout": 4, "epochs": 1, "minibatches": 1, "decoupled": decoupled}
        settings |= {"size": "tiny", "planner": False} if agent_name == "m3po" else {"anneal_lr": False}
        agent = make_agent(agent_name, venv.single_observation_space, 7, 5, settings)
        ro = collect(agent, venv, 4)
        for g in agent.optim.param_groups:
            g["lr"] = 1e-2  # one large step, so the acting weights are clearly behind
        agent.update(ro)
        ro.stale = True
        return agent.update(ro)

    decoupled, coupled = lagged(True), lagged(False)
    assert decoupled["approx_kl"] < 1e-8 < 1e-4 < coupled["approx_kl"]
    if agent_name == "m3po":
        assert abs(decoupled["behaviour_weight"] - 1.0) > 1e-3 and "behaviour_weight" not in coupled
