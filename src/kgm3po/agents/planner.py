"""MPPI in M3PO's latent space with the policy as a prior (docs/architecture.md §7).

A candidate action sequence of ``horizon`` steps is scored by ``sum_t gamma^t R(z_t, a_t) + gamma^H V(z_H)``
through the latent dynamics. Each iteration samples Gaussian sequences around the current mean (plus a fixed
set rolled out from the policy), keeps the ``elites`` best and refits mean and std with softmax weights
(temperature); the first action of the final mean is executed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from kgm3po.agents.world_model import WorldModel
from kgm3po.settings import Bounds, validate


@dataclass(frozen=True)
class PlannerConfig:
    """MPPI in latent space (M3PO's collection planner)."""

    horizon: int = 5
    """Planning horizon (steps)."""
    samples: int = 32
    """Sequences per iteration (including the policy ones). CPU-sized: TD-MPC2 uses 512 / 24 / 6 / 64."""
    policy_samples: int = 8
    """Sequences rolled out from the policy prior."""
    iterations: int = 2
    """MPPI iterations."""
    elites: int = 8
    """Best sequences refitting the sampling distribution."""
    temperature: float = 0.5
    """Softmax temperature of the elite weights (on scores normalised by their spread)."""
    min_std: float = 0.05
    """Lower bound of the sampling std."""
    max_std: float = 1.0
    """Initial sampling std."""

    bounds: ClassVar[Bounds] = {
        "horizon": (1, None),
        "samples": (1, None),
        "policy_samples": (0, None),
        "iterations": (1, None),
        "elites": (1, None),
        "temperature": (1e-6, None),
        "min_std": (0.0, None),
        "max_std": (0.0, None),
    }

    def __post_init__(self) -> None:
        validate(self)
        if self.policy_samples > self.samples or self.elites > self.samples:
            raise ValueError(
                f"plan.policy_samples ({self.policy_samples}) and plan.elites ({self.elites}) must be <= "
                f"plan.samples ({self.samples})"
            )


@torch.no_grad()
def plan(model: WorldModel, z: torch.Tensor, e: torch.Tensor, cfg: PlannerConfig, gamma: float) -> torch.Tensor:
    """First actions (B, A) of MPPI plans from latents ``z`` (B, L) with task embeddings ``e`` (B, E)."""
    B = z.shape[0]
    A = model.log_std.shape[0]
    H, S, P = cfg.horizon, cfg.samples, min(cfg.policy_samples, cfg.samples)
    zs, es = z.repeat_interleave(S, 0), e.repeat_interleave(S, 0)  # (B*S, ·)
    # policy-prior sequences, fixed across iterations
    prior = torch.empty(B, P, H, A)
    zp, ep = z.repeat_interleave(P, 0), e.repeat_interleave(P, 0)
    for t in range(H):
        mean, log_std = model.policy(zp, ep)
        a = (mean + log_std.exp() * torch.randn_like(mean)).clamp(-1, 1)
        prior[:, :, t] = a.view(B, P, A)
        zp = model.next(zp, a, ep)
    mu = torch.zeros(B, H, A)
    std = torch.full((B, H, A), cfg.max_std)
    for _ in range(cfg.iterations):
        noise = torch.randn(B, S - P, H, A)
        actions = torch.cat([prior, (mu.unsqueeze(1) + std.unsqueeze(1) * noise).clamp(-1, 1)], 1)
        score = _score(model, zs, es, actions.view(B * S, H, A), gamma).view(B, S)
        top, idx = score.topk(min(cfg.elites, S), dim=1)
        elite = torch.gather(actions, 1, idx[:, :, None, None].expand(-1, -1, H, A))
        spread = (top.max(1, keepdim=True).values - top.min(1, keepdim=True).values).clamp_min(1e-6)
        w = torch.softmax((top - top.max(1, keepdim=True).values) / (cfg.temperature * spread), 1)
        mu = (w[:, :, None, None] * elite).sum(1)
        std = ((w[:, :, None, None] * (elite - mu.unsqueeze(1)) ** 2).sum(1).sqrt()).clamp(cfg.min_std, cfg.max_std)
    return mu[:, 0]


def _score(model: WorldModel, z: torch.Tensor, e: torch.Tensor, actions: torch.Tensor, gamma: float) -> torch.Tensor:
    total = torch.zeros(z.shape[0])
    discount = 1.0
    for t in range(actions.shape[1]):
        a = actions[:, t]
        total = total + discount * model.reward(z, a, e)
        z = model.next(z, a, e)
        discount *= gamma
    return total + discount * model.value(z, e)
