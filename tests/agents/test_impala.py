"""IMPALA: V-trace against the paper's definition, the RL loss reaches the GNN, checkpoints and weights."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from kgm3po.agents import make_agent
from kgm3po.agents.common import gaussian_log_prob
from kgm3po.agents.impala import IMPALAConfig
from kgm3po.agents.returns import gae, vtrace
from kgm3po.agents.rollout import concat
from kgm3po.models import obs_to_torch
from kgm3po.train.collect import RolloutStepper
from tests.agents.helpers import gradient_reach


def _unrolls(T: int, N: int, seed: int):
    """Random unrolls with terminations and truncations; ``next_values`` consistent with ``values``."""
    g = torch.Generator().manual_seed(seed)
    values = torch.randn(T, N, generator=g)
    rewards = torch.randn(T, N, generator=g)
    ends = torch.rand(T, N, generator=g)
    terminated = (ends < 0.15).float()
    truncated = ((ends >= 0.15) & (ends < 0.3)).float()
    next_values = torch.randn(T, N, generator=g)  # V of the final / bootstrap observation where it matters
    cont = 1 - terminated - truncated
    next_values[:-1] = torch.where(cont[:-1] > 0, values[1:], next_values[:-1])
    log_rhos = 0.8 * torch.randn(T, N, generator=g)
    return log_rhos, rewards, values, next_values, terminated, truncated


def _reference(log_rhos, rewards, values, next_values, terminated, truncated, gamma, rho_bar, c_bar, lam):
    """IMPALA eq. 1 term by term: v_s = V(x_s) + sum_t gamma^(t-s) (prod_{i<t} c_i) delta_t, the sum running to
    the end of the episode or the unroll; the policy-gradient advantage uses v_{s+1} (V of a final state)."""
    cols = [x.numpy().astype(float).T for x in (log_rhos, rewards, values, next_values, terminated, truncated)]
    vs, adv = zip(*(_reference_env(*env, gamma, rho_bar, c_bar, lam) for env in zip(*cols, strict=True)), strict=True)
    return np.stack(vs, 1), np.stack(adv, 1)


def _reference_env(log_rho, r, v, v_next, term, trunc, gamma, rho_bar, c_bar, lam):
    """One env's (T,) unroll."""
    T = len(r)
    rho = [min(rho_bar, math.exp(x)) for x in log_rho]
    c = [lam * min(c_bar, math.exp(x)) for x in log_rho]
    done = [bool(term[t] or trunc[t]) for t in range(T)]
    delta = [rho[t] * (r[t] + (0.0 if term[t] else gamma * v_next[t]) - v[t]) for t in range(T)]
    vs = np.zeros(T)
    for s in range(T):
        total, t = v[s], s
        while True:
            total += gamma ** (t - s) * math.prod(c[s:t]) * delta[t]
            if done[t] or t == T - 1:
                break
            t += 1
        vs[s] = total
    adv = np.zeros(T)
    for s in range(T):
        nxt = v_next[s] if done[s] or s == T - 1 else vs[s + 1]
        adv[s] = rho[s] * (r[s] + (0.0 if term[s] else gamma * nxt) - v[s])
    return vs, adv


@pytest.mark.parametrize(("rho_bar", "c_bar", "lam"), [(1.0, 1.0, 1.0), (0.8, 1.2, 0.9), (2.0, 0.5, 1.0)])
def test_vtrace_matches_the_papers_definition(rho_bar: float, c_bar: float, lam: float):
    args = _unrolls(9, 4, seed=int(rho_bar * 10 + c_bar))
    assert args[4].sum() > 0 and args[5].sum() > 0  # both kinds of episode end occur
    out = vtrace(*args, gamma=0.9, rho_bar=rho_bar, c_bar=c_bar, lam=lam)
    vs, adv = _reference(*args, gamma=0.9, rho_bar=rho_bar, c_bar=c_bar, lam=lam)
    np.testing.assert_allclose(out.vs.numpy(), vs, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(out.pg_advantages.numpy(), adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(out.rhos.numpy(), args[0].exp().numpy(), rtol=1e-6)


def test_vtrace_on_policy_is_the_n_step_and_lambda_return():
    log_rhos, rewards, values, next_values, term, trunc = _unrolls(10, 3, seed=3)
    zeros = torch.zeros_like(log_rhos)
    gamma = 0.95
    # λ = 1: the discounted return to the episode's end, bootstrapped unless it terminated
    vs = vtrace(zeros, rewards, values, next_values, term, trunc, gamma).vs
    T, N = values.shape
    for n in range(N):
        for s in range(T):
            ret, disc, t = 0.0, 1.0, s
            while True:
                ret += disc * float(rewards[t, n])
                disc *= gamma
                if term[t, n]:
                    break
                if trunc[t, n] or t == T - 1:
                    ret += disc * float(next_values[t, n])
                    break
                t += 1
            assert float(vs[s, n]) == pytest.approx(ret, abs=1e-5)
    # and with full traces the advantage r + γ vs' - V is the return's advantage vs - V
    pg = vtrace(zeros, rewards, values, next_values, term, trunc, gamma).pg_advantages
    torch.testing.assert_close(pg, vs - values)
    # λ < 1: vs - V is the GAE(λ) advantage, i.e. vs is the λ-return
    out = vtrace(zeros, rewards, values, next_values, term, trunc, gamma, lam=0.8)
    torch.testing.assert_close(out.vs - values, gae(rewards, values, next_values, term, trunc, gamma, 0.8))


def _agent(venv, **overrides):
    return make_agent("impala", venv.single_observation_space, 7, 5, {"rollout": 6, **overrides})


def test_act_samples_and_records_the_behaviour_policy(kg_venv):
    torch.manual_seed(0)
    agent = _agent(kg_venv, log_std_init=0.5)
    obs, _ = kg_venv.reset(seed=0)
    obs_t = obs_to_torch(obs)
    a, extras = agent.act(obs_t)
    assert a.shape == (2, 7) and a.dtype == np.float64 and np.abs(a).max() <= 1.0
    raw = extras["raw_action"]
    assert (raw.abs() > 1).any()  # stored unclipped
    with torch.no_grad():
        mean, log_std, _ = agent.model(obs_t)
    torch.testing.assert_close(extras["logprob"], gaussian_log_prob(raw, mean, log_std))
    assert extras["version"].tolist() == [0, 0]
    det, _ = agent.act(obs_t, deterministic=True)
    np.testing.assert_array_equal(det, mean.clamp(-1, 1).numpy().astype(np.float64))


def test_one_update_moves_the_gnn_and_tracks_policy_lag(kg_venv):
    torch.manual_seed(0)
    agent = _agent(kg_venv)
    stepper = RolloutStepper(kg_venv, seed=0)
    rng = np.random.default_rng(0)
    ro = concat([stepper.run(agent, 6, rng)[0]])
    m: dict = {}
    no_grad, unchanged = gradient_reach(agent.model.encoder.graph, lambda: m.update(agent.update(ro)))
    assert {"policy_loss", "value_loss", "entropy", "rho_mean", "rho_clip_frac", "grad_norm"} <= set(m)
    assert all(np.isfinite(v) for v in m.values())
    assert m["rho_mean"] == pytest.approx(1.0, abs=1e-3) and m["rho_clip_frac"] == 0.0 and m["policy_lag"] == 0.0
    assert not no_grad and not unchanged, (no_grad, unchanged)
    # the same (now stale) unroll again: one update behind, importance weights no longer 1
    m2 = agent.update(ro)
    assert agent.updates == 2 and m2["policy_lag"] == 1.0 and m2["rho_mean"] != pytest.approx(1.0, abs=1e-6)


def test_state_dict_and_policy_state_round_trip(kg_venv):
    torch.manual_seed(1)
    agent = _agent(kg_venv)
    stepper = RolloutStepper(kg_venv, seed=1)
    agent.update(stepper.run(agent, 6, np.random.default_rng(1))[0])
    obs = obs_to_torch(kg_venv.reset(seed=5)[0])
    want, _ = agent.act(obs, deterministic=True)
    torch.manual_seed(2)
    restored = _agent(kg_venv)
    restored.load_state_dict(agent.state_dict())
    got, extras = restored.act(obs, deterministic=True)
    np.testing.assert_array_equal(got, want)
    assert restored.updates == 1 and extras["version"].tolist() == [1, 1]
    assert restored.optim.state_dict()["state"].keys() == agent.optim.state_dict()["state"].keys()
    actor = _agent(kg_venv)
    actor.load_policy_state(agent.policy_state())
    np.testing.assert_array_equal(actor.act(obs, deterministic=True)[0], want)
    assert "optim" not in agent.policy_state()


def test_config_is_checked():
    assert IMPALAConfig().batch == 2 and IMPALAConfig(actors=3, learner_batch=1).batch == 1
    with pytest.raises(ValueError, match="learner_batch"):
        IMPALAConfig(learner_batch=3)
    with pytest.raises(ValueError, match="optimizer"):
        IMPALAConfig(optimizer="sgd")
