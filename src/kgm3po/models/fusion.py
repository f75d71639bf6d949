"""Fused observation encoder ``s_t = [W_I z ‖ W_K q ‖ W_T u ‖ x_prop]`` (architecture §6) and numpy → torch helpers."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from kgm3po.models.config import EncoderConfig, encoder_config
from kgm3po.models.graph import GraphEncoder
from kgm3po.models.image import ImageEncoder
from kgm3po.models.text import TextProjection

TensorDict = dict[str, Any]
"""A (possibly nested) dict of tensors, e.g. an observation with its ``graph`` sub-dict."""


class ObservationEncoder(nn.Module):
    """The shared encoder of every agent: wrist RGB, scene graph (optional), goal embedding and proprio.

    ``s_t = [W_I f_ψ(rgb) ‖ W_K h_φ(graph, goal) ‖ W_T goal ‖ proprio]``. Camera-only (``use_graph=False``; a
    ``graph`` entry in the space or the batch is then ignored) drops ``W_K q``. ``proprio`` is passed raw;
    ``task_id`` is not used (agents add their own task one-hot or embedding). ``out_dim`` is the width of ``s_t``.
    A privileged ``state`` observation (the envs' ``obs_mode="state"``: object poses, no image) takes the
    image's place through a two-layer MLP — an upper-bound regime for the baselines, not part of the design.
    """

    def __init__(self, obs_space: gym.spaces.Dict, cfg: EncoderConfig | str | None = None) -> None:
        super().__init__()
        cfg = encoder_config(cfg)
        self.cfg = cfg
        spaces = obs_space.spaces
        view = "rgb" if "rgb" in spaces or "state" not in spaces else "state"
        missing = [k for k in (view, "proprio", "goal") if k not in spaces]
        if missing:
            raise ValueError(
                f"observation space lacks {', '.join(missing)} (ObservationEncoder needs rgb or state, proprio, goal)"
            )
        goal_dim, prop_dim = spaces["goal"].shape[-1], spaces["proprio"].shape[-1]
        self.view = view
        if view == "rgb":
            self.image: nn.Module = ImageEncoder(tuple(spaces["rgb"].shape[-3:]), cfg.image_channels, cfg.image_dim)
        else:
            d = spaces["state"].shape[-1]
            self.image = nn.Sequential(nn.Linear(d, cfg.image_dim), nn.ReLU(), nn.Linear(cfg.image_dim, cfg.image_dim))
        self.w_image = nn.Linear(cfg.image_dim, cfg.image_proj)
        self.graph: GraphEncoder | None = None
        self.w_knowledge: nn.Linear | None = None
        if cfg.use_graph:
            if "graph" not in spaces:
                raise ValueError("EncoderConfig.use_graph is True but the observation space has no 'graph' entry")
            gspace = spaces["graph"].spaces
            relations = gspace["edges"].shape[-3]
            if relations != cfg.relations:
                raise ValueError(f"graph space has {relations} relation types, EncoderConfig.relations={cfg.relations}")
            self.graph = GraphEncoder(
                gspace["nodes"].shape[-1],
                goal_dim,
                cfg.graph_hidden,
                cfg.graph_layers,
                cfg.relations,
                cfg.knowledge_dim,
                cfg.readout_heads,
            )
            self.w_knowledge = nn.Linear(cfg.knowledge_dim, cfg.knowledge_dim)
        self.text = TextProjection(goal_dim, cfg.text_dim)
        self.proprio_dim = prop_dim
        self.out_dim = cfg.image_proj + (cfg.knowledge_dim if self.graph is not None else 0) + cfg.text_dim + prop_dim

    def freeze_graph(self) -> None:
        """Stop every gradient into the GNN ``h_φ`` (the frozen-GNN ablation); its weights stay as they are."""
        if self.graph is None:
            raise ValueError("this encoder has no graph branch to freeze")
        self.graph.requires_grad_(False)

    def forward(self, obs: Mapping[str, Any]) -> torch.Tensor:
        """``s_t`` [B, out_dim] from a batched observation dict of tensors (see ``obs_to_torch``)."""
        goal = obs["goal"].float()
        parts = [self.w_image(self.image(obs["rgb"] if self.view == "rgb" else obs["state"].float()))]
        if self.graph is not None:
            parts.append(self.w_knowledge(self.graph(obs["graph"], goal)))
        parts += [self.text(goal), obs["proprio"].float()]
        return torch.cat(parts, dim=-1)


def _leaf_to_torch(value: Any, device: torch.device | str | None, add_batch_dim: bool) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        t = value
    else:
        arr = np.asarray(value)
        if not arr.flags.writeable or any(s < 0 for s in arr.strides):
            arr = np.array(arr)  # torch cannot alias read-only or negatively strided memory
        t = torch.from_numpy(arr)
    if add_batch_dim:
        t = t.unsqueeze(0)
    return t if device is None else t.to(device, non_blocking=True)


def obs_to_torch(
    obs: Mapping[str, Any], device: torch.device | str | None = None, add_batch_dim: bool = False
) -> TensorDict:
    """Convert a (nested) numpy observation dict to tensors, keeping dtypes (uint8, bool, float32, int64).

    Zero-copy on CPU (``torch.from_numpy``): the tensors share memory with the arrays, so clone them before
    storing if the source arrays are reused (e.g. a vector env's shared-memory buffers). Read-only or
    negatively strided arrays are copied. ``add_batch_dim`` prepends a batch axis of 1 (single-env obs).
    """
    return {
        k: obs_to_torch(v, device, add_batch_dim)
        if isinstance(v, Mapping)
        else _leaf_to_torch(v, device, add_batch_dim)
        for k, v in obs.items()
    }
