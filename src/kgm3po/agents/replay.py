"""Compact replay storage of observations and the gradient-step loop, shared by the replay agents (SAC, TD-MPC2,
DreamerV3).

Graph node features and the goal embedding are stored in float16, edge masks bit-packed and ``goal_node`` as
int16; images stay uint8. Bytes per transition: the SAC docstring.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812

_BITS = 2 ** torch.arange(8, dtype=torch.uint8)


def pack_bits(x: torch.Tensor) -> torch.Tensor:
    """(B, …) bool → (B, ceil(n / 8)) uint8, n the per-row element count."""
    flat = x.reshape(len(x), -1).to(torch.uint8)
    flat = F.pad(flat, (0, -flat.shape[1] % 8))
    return (flat.view(len(x), -1, 8) * _BITS).sum(-1, dtype=torch.uint8)


def unpack_bits(packed: torch.Tensor, shape: tuple[int, ...]) -> torch.Tensor:
    """Inverse of ``pack_bits``: (B, ceil(n / 8)) uint8 → (B, *shape) bool."""
    bits = (packed.unsqueeze(-1) & _BITS) != 0
    return bits.reshape(len(packed), -1)[:, : math.prod(shape)].reshape(len(packed), *shape)


class CompactObs:
    """Packs a batch of observations into its storage form and back; only the entries the encoder reads."""

    def __init__(self, obs_space: gym.spaces.Dict, view: str) -> None:
        """``view``: the encoder's main input, ``rgb`` or (privileged regime) ``state``."""
        self.view = view
        self.use_graph = "graph" in obs_space.spaces
        self.edge_shape = tuple(obs_space["graph"]["edges"].shape) if self.use_graph else ()

    def pack(self, obs: dict) -> dict:
        out = {k: obs[k] for k in (self.view, "proprio", "task_id")}
        out["goal"] = obs["goal"].to(torch.float16)
        if self.use_graph:
            g = obs["graph"]
            out["graph"] = {
                "nodes": g["nodes"].to(torch.float16),
                "mask": g["mask"].bool(),
                "edges": pack_bits(g["edges"].bool()),
                "goal_node": g["goal_node"].to(torch.int16),
            }
        return out

    def unpack(self, stored: Any) -> dict:
        """Inverse of ``pack`` on a sampled batch (a TensorDict or dict; any leading shape)."""
        out = {k: stored[k] for k in (self.view, "proprio", "task_id")}
        out["goal"] = stored["goal"].float()
        if self.use_graph:
            g = stored["graph"]
            out["graph"] = {
                "nodes": g["nodes"].float(),
                "mask": g["mask"],
                "edges": unpack_bits(g["edges"], self.edge_shape),
                "goal_node": g["goal_node"].long(),
            }
        return out


def mean_metrics(step: Callable[[], dict[str, float]], count: int) -> dict[str, float]:
    """Call ``step`` (one gradient step) ``count`` times; each of its metrics averaged over the calls."""
    stats: dict[str, list[float]] = {}
    for _ in range(count):
        for k, v in step().items():
            stats.setdefault(k, []).append(v)
    return {k: float(np.mean(v)) for k, v in stats.items()}
