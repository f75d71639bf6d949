"""SAC: warm-up, update-to-data ratio, the critic loss reaches the GNN and the actor loss does not, random
shift, tanh log-probability, checkpoint round trip and resume refill, task conditioning, compact replay."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch
from torch.distributions import Independent, Normal, TransformedDistribution
from torch.distributions.transforms import TanhTransform

from kgm3po.agents import make_agent
from kgm3po.agents.common import random_shift, squashed_gaussian
from kgm3po.agents.replay import pack_bits, unpack_bits
from kgm3po.agents.rollout import flatten
from kgm3po.agents.sac import SACConfig
from kgm3po.envs.vector import make_vector_env
from kgm3po.models import obs_to_torch
from kgm3po.tasks import TASK_ORDER
from tests.agents.helpers import collect, gradient_reach

FAST = {"rollout": 4, "batch_size": 8, "learning_starts": 8, "capacity": 64}
"""Tiny overrides: 2 envs x 4 steps = 8 transitions per update, warm-up over after the first."""


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


def test_warmup_is_uniform_random_reproducible_and_does_not_learn(venv):
    agent = make_agent("sac", venv.single_observation_space, 7, 5, {**FAST, "learning_starts": 16})
    obs = obs_to_torch(venv.reset(seed=0)[0])
    a1, extras = agent.act(obs, rng=np.random.default_rng(3))
    a2, _ = agent.act(obs, rng=np.random.default_rng(3))
    assert a1.dtype == np.float64 and a1.shape == (2, 7) and extras == {}
    assert np.array_equal(a1, a2) and np.array_equal(a1, np.random.default_rng(3).uniform(-1, 1, (2, 7)))
    rng = np.random.default_rng(0)
    many = np.concatenate([agent.act(obs, rng=rng)[0] for _ in range(300)])
    assert many.min() >= -1 and many.max() <= 1 and many.min() < -0.99 and many.max() > 0.99
    assert abs(many.mean()) < 0.05 and abs(many.std() - 1 / np.sqrt(3)) < 0.03  # U(-1, 1): std 0.577
    # evaluation uses the policy even during the warm-up
    det = agent.act(obs, deterministic=True)[0]
    assert np.array_equal(det, agent.act(obs, deterministic=True)[0]) and not np.allclose(det, a1)
    before = {n: p.clone() for n, p in agent.critic.named_parameters()}
    m = agent.update(collect(agent, venv, 4, np.random.default_rng(1)))
    assert m["grad_steps"] == 0 and m["buffer_size"] == 8 and "critic_loss" not in m and agent.warming_up
    assert all(torch.equal(p, before[n]) for n, p in agent.critic.named_parameters())


def test_update_runs_utd_times_transitions_gradient_steps(venv):
    agent = make_agent("sac", venv.single_observation_space, 7, 5, {**FAST, "utd": 0.3, "learning_starts": 16})
    counts = []
    for _ in range(5):
        m = agent.update(collect(agent, venv, 4, np.random.default_rng(0)))
        counts.append(int(m["grad_steps"]))
    # 8 transitions per update, learning from the 2nd update on (16 stored): cumulative round(0.3 * 8 * k)
    assert counts == [0, 2, 5, 7, 10]
    assert agent.grad_steps == 10 and agent.env_steps == 40 and not agent.warming_up
    for key in ("critic_loss", "actor_loss", "alpha", "q_mean", "entropy", "buffer_size", "grad_steps", "grad_norm"):
        assert np.isfinite(m[key]), key


def test_privileged_state_regime_stores_and_learns():
    """``--obs state``: no image, so the replay stores ``state`` and the critic update skips the augmentation."""
    v = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=0, obs_mode="state")
    try:
        agent = make_agent("sac", v.single_observation_space, 7, 5, {**FAST, "utd": 0.5, "learning_starts": 8})
        before = {n: p.clone() for n, p in agent.critic.named_parameters()}
        for _ in range(2):
            m = agent.update(collect(agent, v, 4, np.random.default_rng(0)))
    finally:
        v.close()
    assert m["grad_steps"] > 0 and np.isfinite(m["critic_loss"])
    stored = set(agent.buffer.storage._storage["obs"].keys())
    assert "state" in stored and "rgb" not in stored
    assert any(not torch.equal(p, before[n]) for n, p in agent.critic.named_parameters())


def test_one_update_on_camera_kg_reaches_and_moves_every_gnn_parameter(kg_venv):
    agent = make_agent("sac", kg_venv.single_observation_space, 7, 5, {**FAST, "utd": 0.125})
    gnn = agent.critic.encoder.graph
    assert gnn is not None and agent.critic_target.encoder.graph is not None
    ro = collect(agent, kg_venv, 4, np.random.default_rng(0))
    no_grad, unchanged = gradient_reach(gnn, lambda: agent.update(ro))
    assert agent.grad_steps == 1
    assert not no_grad, f"GNN parameters without gradient: {sorted(no_grad)}"
    assert not unchanged, f"GNN parameters not updated: {sorted(unchanged)}"


def test_camera_only_agent_has_no_gnn(venv):
    agent = make_agent("sac", venv.single_observation_space, 7, 5, FAST)
    assert agent.critic.encoder.graph is None and not agent.use_graph


def test_actor_loss_does_not_reach_the_encoder(kg_venv):
    agent = make_agent("sac", kg_venv.single_observation_space, 7, 5, {**FAST, "actor_every": 1, "utd": 0.0})
    agent.update(collect(agent, kg_venv, 4, np.random.default_rng(0)))
    encoder_ids = {id(p) for p in agent.critic.encoder.parameters()}
    assert not encoder_ids & {id(p) for g in agent.actor_optim.param_groups for p in g["params"]}
    calls = dict.fromkeys((n for n, _ in agent.critic.encoder.named_parameters()), 0)
    handles = [
        p.register_hook(lambda g, n=n: calls.__setitem__(n, calls[n] + 1))
        for n, p in agent.critic.encoder.named_parameters()
    ]
    actor_before = [p.clone() for p in agent.actor.parameters()]
    metrics = agent.gradient_step()  # a critic step and, with actor_every=1, an actor step
    for h in handles:
        h.remove()
    assert "actor_loss" in metrics
    assert not all(torch.equal(p, q) for p, q in zip(agent.actor.parameters(), actor_before, strict=True))
    assert set(calls.values()) == {1}, "the encoder got a gradient from more than the critic loss"
    # and the actor step alone leaves the encoder untouched
    enc_before = [p.clone() for p in agent.critic.encoder.parameters()]
    obs = agent.unpack(agent.buffer.sample(8)["obs"])
    agent.actor_step(agent.critic.features(obs).detach())
    assert all(torch.equal(p, q) for p, q in zip(agent.critic.encoder.parameters(), enc_before, strict=True))


def _edge_shift(img: np.ndarray, dy: int, dx: int, pad: int = 4) -> np.ndarray:
    """Reference: edge-pad (C, H, W) by ``pad`` and crop at offset (pad + dy, pad + dx)."""
    _, H, W = img.shape
    p = np.pad(img, ((0, 0), (pad, pad), (pad, pad)), mode="edge")
    return p[:, pad + dy : pad + dy + H, pad + dx : pad + dx + W]


def test_random_shift_moves_each_image_by_at_most_4_px():
    x = torch.randint(0, 256, (64, 3, 64, 64), dtype=torch.uint8)
    y = random_shift(x, 4)
    assert y.shape == x.shape and y.dtype == torch.uint8
    shifts = []
    for i in range(len(x)):
        img, out = x[i].numpy(), y[i].numpy()
        offsets = [(dy, dx) for dy in range(-4, 5) for dx in range(-4, 5)]
        found = [o for o in offsets if np.array_equal(out, _edge_shift(img, *o))]
        assert len(found) == 1, f"sample {i}: not an edge-replicated shift within 4 px"
        shifts.append(found[0])
    assert sum(s == (0, 0) for s in shifts) < len(x) // 4  # per-sample, not the identity for most samples
    assert len(set(shifts)) > 20  # offsets drawn per sample, not one for the batch


def test_tanh_log_prob_matches_transformed_distribution():
    mean = torch.randn(1000, 7, dtype=torch.float64)
    log_std = torch.empty(1000, 7, dtype=torch.float64).uniform_(-1.5, 0.3)
    action, logp = squashed_gaussian(mean, log_std)
    dist = TransformedDistribution(Independent(Normal(mean, log_std.exp()), 1), [TanhTransform()])
    assert action.abs().max() < 1
    assert torch.allclose(logp, dist.log_prob(action), atol=1e-6, rtol=1e-6)
    det, _ = squashed_gaussian(mean, log_std, deterministic=True)
    assert torch.equal(det, torch.tanh(mean))


def test_td_target_bootstraps_truncation_not_termination(venv):
    agent = make_agent("sac", venv.single_observation_space, 7, 5, FAST)
    ro = collect(agent, venv, 4, np.random.default_rng(0))
    ro.truncated[-1] = 1.0
    ro.terminated[-2] = 1.0
    agent.store(ro)
    stored = agent.buffer.storage._storage["terminated"][:8]
    assert stored.tolist() == [False] * 4 + [True] * 2 + [False] * 2  # truncated steps stay non-terminal
    nxt = flatten(ro.next_obs)
    r = torch.ones(8)
    cont = agent.td_target(nxt, r, torch.zeros(8))
    done = agent.td_target(nxt, r, torch.ones(8))
    assert torch.equal(done, r) and not torch.allclose(cont, r)


def test_state_dict_round_trip_and_resume_refill(venv):
    cfg = {**FAST, "utd": 0.3}
    a = make_agent("sac", venv.single_observation_space, 7, 5, cfg)
    for _ in range(2):
        a.update(collect(a, venv, 4, np.random.default_rng(0)))
    assert a.grad_steps == 5 and a.utd_debt != 0 and a.alpha != SACConfig().init_temperature
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)  # as the trainer's checkpoints do
    state = torch.load(io.BytesIO(buf.getvalue()), weights_only=True)
    torch.manual_seed(1)
    b = make_agent("sac", venv.single_observation_space, 7, 5, cfg)
    obs = obs_to_torch(venv.reset(seed=5)[0])
    assert not np.allclose(a.act(obs, deterministic=True)[0], b.act(obs, deterministic=True)[0])
    b.load_state_dict(state)
    assert (b.env_steps, b.grad_steps, b.utd_debt, b.alpha) == (a.env_steps, a.grad_steps, a.utd_debt, a.alpha)
    assert np.array_equal(a.act(obs, deterministic=True)[0], b.act(obs, deterministic=True)[0])
    torch.manual_seed(7)
    sa = a.act(obs)[0]
    torch.manual_seed(7)
    assert np.array_equal(sa, b.act(obs)[0])
    for x, y in zip(a.critic_target.parameters(), b.critic_target.parameters(), strict=True):
        assert torch.equal(x, y)
    assert a.critic_optim.state_dict()["state"][0]["step"] == b.critic_optim.state_dict()["state"][0]["step"]
    # resume: the buffer is empty; act with the policy (not uniform from rng) and refill before learning
    assert len(b.buffer) == 0 and not b.warming_up
    uniform = np.random.default_rng(0).uniform(-1, 1, (2, 7))
    assert not np.array_equal(b.act(obs, rng=np.random.default_rng(0))[0], uniform)
    m = b.update(collect(b, venv, 2, seed=1))  # 4 transitions < learning_starts 8
    assert m["grad_steps"] == 5 and m["buffer_size"] == 4
    m = b.update(collect(b, venv, 2, seed=2))
    assert m["buffer_size"] == 8 and m["grad_steps"] == 6  # refilled: round(-0.2 carried + 0.3 * 4) = 1 step


def test_task_one_hot_changes_the_q_inputs(venv):
    n = len(TASK_ORDER)
    agent = make_agent("sac", venv.single_observation_space, 7, n, FAST)
    obs = obs_to_torch(venv.reset(seed=0)[0])
    other = {**obs, "task_id": torch.roll(obs["task_id"], 1, dims=-1)}
    assert not torch.equal(other["task_id"], obs["task_id"])
    with torch.no_grad():
        x, y = agent.critic.features(obs), agent.critic.features(other)
        a = torch.zeros(2, 7)
        q, q_other = agent.critic.q(x, a), agent.critic.q(y, a)
    assert torch.equal(x[:, -n:], obs["task_id"]) and torch.equal(y[:, :-n], x[:, :-n])
    assert not torch.allclose(q[0], q_other[0]) and not torch.allclose(q[1], q_other[1])


def test_replay_stores_graph_compactly(kg_venv, venv):
    agent = make_agent("sac", kg_venv.single_observation_space, 7, 5, FAST)
    ro = collect(agent, kg_venv, 4, np.random.default_rng(0))
    agent.store(ro)
    storage = agent.buffer.storage._storage
    assert storage["obs", "graph", "nodes"].dtype == torch.float16
    assert storage["obs", "graph", "edges"].dtype == torch.uint8 and storage["obs", "graph", "edges"].shape[-1] == 288
    nbytes = agent.bytes_per_transition()
    naive = 2 * sum(v[0].numel() * v.element_size() for v in _leaves(flatten(ro.obs)))
    assert naive > 80_000 and nbytes < 54_000, (naive, nbytes)
    # the round trip: exact for rgb / masks / edges / goal node, float16-close for nodes and goal
    obs = flatten(ro.obs)
    back = agent.unpack(agent.pack(obs))
    g, bg = obs["graph"], back["graph"]
    assert torch.equal(bg["edges"], g["edges"]) and torch.equal(bg["mask"], g["mask"])
    assert torch.equal(bg["goal_node"], g["goal_node"]) and torch.equal(back["rgb"], obs["rgb"])
    assert bg["nodes"].dtype == torch.float32 and torch.allclose(bg["nodes"], g["nodes"], atol=2e-3, rtol=1e-3)
    assert torch.allclose(back["goal"], obs["goal"], atol=1e-3)
    cam = make_agent("sac", venv.single_observation_space, 7, 5, FAST)
    cam.store(collect(cam, venv, 4, np.random.default_rng(0)))
    assert "graph" not in cam.buffer.storage._storage["obs"] and cam.bytes_per_transition() < 27_000


def test_pack_bits_round_trip():
    x = torch.rand(5, 3, 7, 6) > 0.5  # 126 bits per row: padded to 16 bytes
    packed = pack_bits(x)
    assert packed.shape == (5, 16) and packed.dtype == torch.uint8
    assert torch.equal(unpack_bits(packed, (3, 7, 6)), x)


def test_config_validation():
    with pytest.raises(ValueError, match="capacity"):
        SACConfig(capacity=100, learning_starts=1000)
    with pytest.raises(ValueError, match="unknown sac setting"):
        make_agent("sac", None, 7, 5, {"bach_size": 4})


def _leaves(obs):
    if isinstance(obs, dict):
        for v in obs.values():
            yield from _leaves(v)
    else:
        yield obs
