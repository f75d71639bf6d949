"""Goal text projection ``W_T`` (docs/architecture.md §6)."""

from __future__ import annotations

import torch
from torch import nn


class TextProjection(nn.Module):
    """``W_T u``: a trainable linear map of the frozen goal embedding ``u = e(g)``.

    ``u`` is the precomputed sentence embedding in the observation (``goal``, 384-d, cached per goal string
    by the env), so the embedder itself is never trained and never runs here.
    """

    def __init__(self, in_dim: int = 384, out_dim: int = 32) -> None:
        super().__init__()
        self.proj = nn.Linear(in_dim, out_dim)
        self.out_dim = out_dim

    def forward(self, goal: torch.Tensor) -> torch.Tensor:
        return self.proj(goal.float())
