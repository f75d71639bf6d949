"""Shapes, padding/permutation invariance, sensitivity and gradients of the observation encoder."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kgm3po.models import (
    ENCODER_PRESETS,
    EncoderConfig,
    GraphEncoder,
    ImageEncoder,
    ObservationEncoder,
    encoder_config,
    obs_to_torch,
)
from kgm3po.models.graph import NodeInput
from tests.models.fakes import make_space, random_obs


def _clone(obs: dict) -> dict:
    return {k: _clone(v) if isinstance(v, dict) else v.copy() for k, v in obs.items()}


def _q(enc: ObservationEncoder, obs: dict) -> torch.Tensor:
    t = obs_to_torch(obs)
    with torch.no_grad():
        return enc.graph(t["graph"], t["goal"])


@pytest.fixture(scope="module")
def kg_encoder() -> ObservationEncoder:
    torch.manual_seed(1)
    return ObservationEncoder(make_space(graph=True), EncoderConfig()).eval()


@pytest.mark.parametrize("graph", [False, True])
@pytest.mark.parametrize("batch", [1, 7])
def test_shapes_and_out_dim(graph: bool, batch: int) -> None:
    enc = ObservationEncoder(make_space(graph=True), EncoderConfig(use_graph=graph))
    cfg = enc.cfg
    expected = cfg.image_proj + cfg.text_dim + 22 + (cfg.knowledge_dim if graph else 0)
    assert enc.out_dim == expected
    assert (enc.graph is not None) == graph
    out = enc(obs_to_torch(random_obs(batch, graph=graph)))
    assert out.shape == (batch, expected) and out.dtype == torch.float32
    assert torch.isfinite(out).all()


def test_camera_space_and_missing_graph() -> None:
    enc = ObservationEncoder(make_space(graph=False), EncoderConfig(use_graph=False))
    assert enc(obs_to_torch(random_obs(2, graph=False))).shape == (2, enc.out_dim)
    with pytest.raises(ValueError, match="no 'graph' entry"):
        ObservationEncoder(make_space(graph=False), EncoderConfig())
    with pytest.raises(ValueError, match="relation types"):
        ObservationEncoder(make_space(graph=True), EncoderConfig(relations=4))


def test_uint8_and_float_rgb_agree(kg_encoder: ObservationEncoder) -> None:
    obs = obs_to_torch(random_obs(3))
    as_float = dict(obs, rgb=obs["rgb"].float() / 255.0)
    with torch.no_grad():
        torch.testing.assert_close(kg_encoder(obs), kg_encoder(as_float), atol=1e-5, rtol=0)


@pytest.mark.parametrize("size", [32, 48, 96])
def test_image_encoder_sizes(size: int) -> None:
    enc = ImageEncoder((3, size, size), channels=8, out_dim=16)
    x = torch.randint(0, 256, (2, 3, size, size), dtype=torch.uint8)
    assert enc(x).shape == (2, 16)
    with pytest.raises(ValueError, match="32"):
        ImageEncoder((3, 16, 16))


def test_padding_invariance(kg_encoder: ObservationEncoder) -> None:
    obs = random_obs(4, seed=3)
    other = _clone(obs)
    g, rng = other["graph"], np.random.default_rng(9)
    pad = ~g["mask"]
    g["nodes"][pad] = rng.normal(size=g["nodes"][pad].shape) * 10
    touch = pad[:, None, :, None] | pad[:, None, None, :]  # edges from or to a padded slot
    g["edges"] = np.where(touch, rng.random(g["edges"].shape) < 0.5, g["edges"])
    with torch.no_grad():
        torch.testing.assert_close(kg_encoder(obs_to_torch(obs)), kg_encoder(obs_to_torch(other)), atol=1e-6, rtol=0)


def test_permutation_invariance(kg_encoder: ObservationEncoder) -> None:
    obs = random_obs(5, seed=4)
    perm_obs = _clone(obs)
    g, pg = obs["graph"], perm_obs["graph"]
    rng = np.random.default_rng(5)
    for b in range(5):
        perm = np.r_[0, 1 + rng.permutation(15)]  # new slot i holds old node perm[i]; the end-effector stays
        inv = np.argsort(perm)
        pg["nodes"][b] = g["nodes"][b][perm]
        pg["mask"][b] = g["mask"][b][perm]
        pg["edges"][b] = g["edges"][b][:, perm][:, :, perm]
        pg["goal_node"][b] = inv[g["goal_node"][b]]
    torch.testing.assert_close(_q(kg_encoder, obs), _q(kg_encoder, perm_obs), atol=1e-5, rtol=0)


def test_graph_matters(kg_encoder: ObservationEncoder) -> None:
    obs = random_obs(1, seed=6)
    base = _q(kg_encoder, obs)
    valid = np.flatnonzero(obs["graph"]["mask"][0])
    moved = _clone(obs)
    moved["graph"]["nodes"][0, valid[0], 0:3] += 0.5  # a valid node's centre
    assert (base - _q(kg_encoder, moved)).abs().max() > 1e-4
    rewired = _clone(obs)
    i, j = valid[0], valid[1]
    rewired["graph"]["edges"][0, 0, i, j] ^= True  # toggle one "on" edge between valid nodes
    assert (base - _q(kg_encoder, rewired)).abs().max() > 1e-5
    no_goal = _clone(obs)
    no_goal["graph"]["goal_node"][0] = -1
    assert (base - _q(kg_encoder, no_goal)).abs().max() > 1e-4


def test_empty_graph_is_finite(kg_encoder: ObservationEncoder) -> None:
    obs = random_obs(3, seed=7)
    obs["graph"]["mask"][1] = False
    obs["graph"]["goal_node"][1] = -1
    t = obs_to_torch(obs)
    with torch.no_grad():
        out, q = kg_encoder(t), kg_encoder.graph(t["graph"], t["goal"])
    assert torch.isfinite(out).all()
    assert torch.equal(q[1], torch.zeros_like(q[1])) and q[0].abs().sum() > 0


def test_gradients_reach_every_gnn_parameter() -> None:
    enc = ObservationEncoder(make_space(graph=True), EncoderConfig())
    obs = obs_to_torch(random_obs(8, seed=8))
    target = torch.randn(8, enc.out_dim)
    loss = ((enc(obs) - target) ** 2).mean()
    loss.backward()
    gnn = enc.graph
    assert isinstance(gnn, GraphEncoder)
    named = dict(gnn.named_parameters())
    for name in (
        "input.geometry.weight",
        "input.label.weight",
        "query.weight",
        "key.weight",
        "value.weight",
        "out.2.weight",
    ):
        assert name in named
    for name, p in named.items():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    for k, layer in enumerate(gnn.layers):
        per_relation = layer.weight.grad.abs().sum(dim=(1, 2))
        assert (per_relation > 0).all(), f"layer {k}: relations without gradient {per_relation.tolist()}"
    before = {n: p.detach().clone() for n, p in named.items()}
    torch.optim.Adam(enc.parameters(), lr=1e-3).step()
    for name, p in named.items():
        assert not torch.equal(before[name], p.detach()), name


def test_presets_and_config() -> None:
    assert set(ENCODER_PRESETS) == {"small", "default", "large"}
    assert encoder_config(None) == encoder_config("default") == EncoderConfig()
    assert encoder_config({"graph_layers": 3}).graph_layers == 3
    with pytest.raises(ValueError, match="valid: small, default, large"):
        encoder_config("huge")
    with pytest.raises(ValueError, match="unknown encoder setting"):
        encoder_config({"width": 3})
    with pytest.raises(ValueError, match="readout_heads"):
        EncoderConfig(graph_hidden=30, readout_heads=4)
    with pytest.raises(ValueError, match="positive"):
        EncoderConfig(text_dim=0)
    obs = obs_to_torch(random_obs(2))
    for name in ("small", "large"):
        enc = ObservationEncoder(make_space(graph=True), name)
        assert enc(obs).shape == (2, enc.out_dim)


def test_zero_message_layers() -> None:
    enc = ObservationEncoder(make_space(graph=True), EncoderConfig(graph_layers=0))
    assert enc(obs_to_torch(random_obs(2))).shape == (2, enc.out_dim)


def test_amount_of_padding_is_irrelevant(kg_encoder: ObservationEncoder) -> None:
    obs = random_obs(1, seed=10)
    g = obs["graph"]
    valid = np.flatnonzero(g["mask"][0])
    n = len(valid)
    order = np.concatenate([valid, np.flatnonzero(~g["mask"][0])])  # valid nodes first
    inv = np.argsort(order)
    compact = {
        "nodes": g["nodes"][:, order[: n + 1]],
        "mask": g["mask"][:, order[: n + 1]],
        "edges": g["edges"][:, :, order[: n + 1]][:, :, :, order[: n + 1]],
        "goal_node": inv[g["goal_node"]],
    }
    t, c = obs_to_torch(obs), obs_to_torch(compact)
    with torch.no_grad():
        full, short = kg_encoder.graph(t["graph"], t["goal"]), kg_encoder.graph(c, t["goal"])
    torch.testing.assert_close(full, short, atol=1e-5, rtol=0)


def test_node_input_resolves_centimetre_moves() -> None:
    """A 5 cm move of one object changes its input state by > 4 % (a single layer over the raw row: ~2 %)."""
    changes = []
    for seed in range(10):
        torch.manual_seed(seed)
        rng = np.random.default_rng(seed)
        nodes = np.zeros((1, 6, 19 + 384), np.float32)
        nodes[0, :, 0:3] = rng.uniform([0.3, -0.3, 0.0], [0.7, 0.3, 0.3], (6, 3))
        nodes[0, :, 3:6] = rng.uniform(0.02, 0.1, (6, 3))
        nodes[0, :, 6] = nodes[0, :, 10] = 1.0
        label = rng.normal(size=(6, 384))
        nodes[0, :, 12:396] = label / np.linalg.norm(label, axis=1, keepdims=True)
        x = torch.from_numpy(nodes)
        moved = x.clone()
        moved[0, 3, 0] += 0.05
        layer, mask = NodeInput(x.shape[-1], 64), torch.ones(1, 6, dtype=torch.bool)
        with torch.no_grad():
            a, b = layer(x, mask)[0, 3], layer(moved, mask)[0, 3]
        changes.append(((a - b).norm() / a.norm()).item())
    assert np.mean(changes) > 0.04
