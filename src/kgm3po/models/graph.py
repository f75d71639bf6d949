"""Graph encoder ``h_φ`` (architecture §6): relation-typed message passing on the padded scene graph + goal readout.

Graphs arrive as dense padded tensors (``nodes`` [B, N, F], ``mask`` [B, N], ``edges`` [B, R, N, N],
``goal_node`` [B]; ``kgm3po.knowledge.tensors``) with ``N <= 16``, so message passing is a batched dense
matmul/einsum over the adjacency: no sparse graph library (PyG) is needed, and at this size the dense form
is both the simplest and a fast one (about 1.2-1.5 ms for a forward of 16 graphs on a 2-core CPU).

Node input (``NodeInput``): the raw feature row mixes metres (centres of ~0.5 m, extents of a few cm), a
unit-norm 384-d label embedding and 0/1 flags, and one linear layer over that row let the label columns drown
the geometry. So geometry and label are projected
apart and summed: centres and extents in units of ``GEOMETRY_UNIT`` (10 cm), each centre also relative to the
end-effector (slot 0 by the tensor contract, ``kgm3po.knowledge.graph``) — the offset a reaching policy needs
— and the label scaled to unit variance per column.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch
from torch import nn

from kgm3po.knowledge.tensors import CENTRE, EMBEDDING_START, EXTENT, GEOMETRY, ROTATION, feature_dim

GEOMETRY_UNIT = 0.1
"""Metres per unit of the centre, offset and extent inputs of ``NodeInput``."""


class NodeInput(nn.Module):
    """Node feature rows [B, N, F] → [B, N, H]: ``W_g [Δc, c, e, rot, flags] / u + W_l √D·label``, then LayerNorm.

    ``Δc`` is the centre minus the end-effector's (slot 0; zero offset when slot 0 is padding), ``c`` the centre,
    ``e`` the extent (both / ``GEOMETRY_UNIT``), ``rot`` the 6-D rotation, ``flags`` visible / since-seen / moved /
    affordances, ``label`` the D-dim embedding.
    """

    def __init__(self, node_dim: int, hidden: int) -> None:
        super().__init__()
        self.embed_dim = node_dim - feature_dim(0)
        if self.embed_dim < 1:
            raise ValueError(f"node rows of width {node_dim} hold no label embedding (need > {feature_dim(0)})")
        self.flags = EMBEDDING_START + self.embed_dim
        # centre relative to the end-effector, then the node's own geometry and flags
        geometry = (CENTRE.stop - CENTRE.start) + (GEOMETRY.stop - GEOMETRY.start) + (node_dim - self.flags)
        self.geometry = nn.Linear(geometry, hidden)
        self.label = nn.Linear(self.embed_dim, hidden, bias=False)
        self.norm = nn.LayerNorm(hidden)

    def forward(self, nodes: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        centre = nodes[..., CENTRE]
        ee = centre[:, :1] * mask[:, :1].unsqueeze(-1).to(nodes.dtype)
        geometry = torch.cat(
            [
                (centre - ee) / GEOMETRY_UNIT,
                centre / GEOMETRY_UNIT,
                nodes[..., EXTENT] / GEOMETRY_UNIT,
                nodes[..., ROTATION],
                nodes[..., self.flags :],
            ],
            dim=-1,
        )
        label = nodes[..., EMBEDDING_START : self.flags] * math.sqrt(self.embed_dim)
        return self.norm(self.geometry(geometry) + self.label(label))


class RelationalLayer(nn.Module):
    """One R-GCN layer: ``h_i' = LN(h_i + ReLU(W_0 h_i + b + Σ_r W_r · mean_{j: edges[r,i,j]} h_j))``.

    Node ``i`` aggregates the nodes ``j`` it stands in relation ``r`` to (``edges[r, i, j]`` = "i <r> j"),
    mean-normalised by that per-relation degree. Only this direction is used: the relation set is closed
    under inversion (on/under, inside/contains, in_front_of/behind, left_of/right_of; near is symmetric), so
    ``j`` hears ``i`` through the inverse type and information flows both ways without doubling the weights.
    """

    def __init__(self, hidden: int, relations: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(relations, hidden, hidden))
        """``W_r`` (input × output per relation)."""
        nn.init.uniform_(self.weight, -1.0 / math.sqrt(hidden), 1.0 / math.sqrt(hidden))
        self.root = nn.Linear(hidden, hidden)
        self.norm = nn.LayerNorm(hidden)

    def forward(self, h: torch.Tensor, adj: torch.Tensor, node_mask: torch.Tensor) -> torch.Tensor:
        """``h`` [B, N, H], ``adj`` [B, R, N, N] row-normalised and masked, ``node_mask`` [B, N, 1] float."""
        B, N, H = h.shape
        agg = adj @ h.unsqueeze(1)  # [B, R, N, H]: per-relation mean of the neighbours' states
        msg = agg.transpose(1, 2).reshape(B, N, -1) @ self.weight.reshape(-1, H)  # Σ_r agg_r W_r, one matmul
        return self.norm(h + torch.relu(self.root(h) + msg)) * node_mask


class GraphEncoder(nn.Module):
    """``h_φ``: node projection → ``layers`` × ``RelationalLayer`` → goal-conditioned attention readout → ``q_t``.

    Padding: masked nodes are zeroed at every layer and all their edges are dropped, so they neither send nor
    receive; the readout attends over valid nodes only. The output is invariant to the padding content and to
    permutations of the valid nodes after slot 0, the end-effector (``goal_node`` remapped accordingly).

    Readout: multi-head attention with the query from the goal embedding and keys/values from the node states,
    concatenated with the state of ``goal_node`` (zeros when it is -1 or points at a masked slot), then a
    two-layer MLP → ``q_t`` [B, out_dim]. Rows without any valid node return exact zeros.
    """

    def __init__(
        self,
        node_dim: int,
        goal_dim: int = 384,
        hidden: int = 64,
        layers: int = 2,
        relations: int = 9,
        out_dim: int = 32,
        heads: int = 4,
    ) -> None:
        super().__init__()
        if hidden % heads:
            raise ValueError(f"heads {heads} must divide hidden {hidden}")
        self.relations, self.heads, self.out_dim = relations, heads, out_dim
        self.input = NodeInput(node_dim, hidden)
        self.layers = nn.ModuleList(RelationalLayer(hidden, relations) for _ in range(layers))
        self.query = nn.Linear(goal_dim, hidden)
        self.key = nn.Linear(hidden, hidden, bias=False)  # a key bias only shifts scores by a per-row constant
        self.value = nn.Linear(hidden, hidden)
        self.out = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.ReLU(), nn.Linear(hidden, out_dim))

    def node_states(self, graph: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Final node states [B, N, H] (zero on masked slots) and the bool mask [B, N]."""
        nodes, mask, edges = graph["nodes"], graph["mask"].bool(), graph["edges"]
        if edges.shape[-3] != self.relations:
            raise ValueError(f"edges have {edges.shape[-3]} relation types, the encoder expects {self.relations}")
        m = mask.unsqueeze(-1).to(nodes.dtype)  # [B, N, 1]
        h = self.input(nodes, mask)  # row-wise (plus slot 0's centre), so padding rows reach their own row...
        h = torch.where(mask.unsqueeze(-1), h, torch.zeros((), dtype=h.dtype, device=h.device))  # ...zeroed here
        if self.layers:
            pair = (mask.unsqueeze(-1) & mask.unsqueeze(-2)).unsqueeze(1)  # [B, 1, N, N]
            adj = (edges.bool() & pair).to(h.dtype)
            adj = adj / adj.sum(-1, keepdim=True).clamp_min(1.0)
            for layer in self.layers:
                h = layer(h, adj, m)
        return h, mask

    def forward(self, graph: Mapping[str, torch.Tensor], goal: torch.Tensor) -> torch.Tensor:
        """``q_t`` [B, out_dim] from the batched graph tensors and the goal embedding [B, goal_dim]."""
        h, mask = self.node_states(graph)
        B, N, H = h.shape
        d = H // self.heads
        q = self.query(goal.to(h.dtype)).view(B, self.heads, d)
        k = self.key(h).view(B, N, self.heads, d)
        v = self.value(h).view(B, N, self.heads, d)
        scores = torch.einsum("bhd,bnhd->bhn", q, k) / math.sqrt(d)
        has_nodes = mask.any(-1)  # [B]
        valid = mask.unsqueeze(1) | ~has_nodes.view(B, 1, 1)  # empty rows: uniform over zeros, no NaN
        attn = torch.softmax(scores.masked_fill(~valid, float("-inf")), dim=-1)
        pooled = torch.einsum("bhn,bnhd->bhd", attn, v).reshape(B, H)
        g = graph["goal_node"].reshape(B).long()
        idx = g.clamp(0, N - 1)
        goal_ok = (g >= 0) & mask.gather(1, idx.unsqueeze(1)).squeeze(1)
        goal_state = h[torch.arange(B, device=h.device), idx] * goal_ok.unsqueeze(-1).to(h.dtype)
        return self.out(torch.cat([pooled, goal_state], dim=-1)) * has_nodes.unsqueeze(-1).to(h.dtype)
