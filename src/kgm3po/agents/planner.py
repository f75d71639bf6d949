"""MPPI in a learned latent space with the policy as a prior: the one planner M3PO and TD-MPC2 share
(docs/architecture.md §7).

A candidate action sequence of ``horizon`` steps is scored by ``sum_t gamma^t R(z_t, a_t) + gamma^H T(z_H)``
through the latent dynamics, ``T`` the model's terminal value. Each iteration samples Gaussian sequences
around the current mean (plus a fixed set rolled out from the policy prior), keeps the ``elites`` best and
refits mean and std with weights ``exp((score - best) / (temperature * scale))``; ``scale`` is the elites'
score spread when ``normalise`` is on (M3PO), else 1 (TD-MPC2's fixed temperature). The mean may be
warm-started from the previous step's plan; the executed action is the final mean's first one, or an elite
drawn by weight plus noise (TD-MPC2's stochastic acting).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import torch

from kgm3po.settings import Bounds, validate


class PlanModel(Protocol):
    """What MPPI reads from a latent model."""

    action_dim: int

    def prior(self, z: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        """An action in [-1, 1] sampled from the policy prior."""

    def next(self, z: torch.Tensor, a: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        """The next latent."""

    def reward(self, z: torch.Tensor, a: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        """The predicted reward."""

    def terminal(self, z: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        """The value after the horizon."""


@dataclass(frozen=True)
class PlannerConfig:
    """MPPI in latent space (M3PO's collection planner; ``tdmpc2.MPPIConfig`` has TD-MPC2's values)."""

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
    """Elite weights ``exp((score - best) / (temperature * scale))``: higher is flatter."""
    normalise: bool = True
    """``scale`` is the elites' score spread (a temperature free of the reward's units); off: 1."""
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
def mppi(
    model: PlanModel,
    z: torch.Tensor,
    e: torch.Tensor,
    cfg: PlannerConfig,
    gamma: float,
    prev_mean: torch.Tensor | None = None,
    draw: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(actions (B, A), final means (B, H, A)) of MPPI plans from latents ``z`` (B, L) with task embeddings
    ``e`` (B, E). ``prev_mean`` (B, H, A): each env's previous plan, shifted by one step as the initial mean
    (None: zeros); ``draw``: execute a weighted elite plus noise instead of the mean's first action."""
    B, A = z.shape[0], model.action_dim
    H, S, P, K = cfg.horizon, cfg.samples, cfg.policy_samples, cfg.elites
    actions = torch.empty(B, S, H, A)
    if P:  # policy-prior sequences, fixed across iterations
        zp, ep = z.repeat_interleave(P, 0), e.repeat_interleave(P, 0)
        for t in range(H):
            a = model.prior(zp, ep)
            actions[:, :P, t] = a.view(B, P, A)
            if t < H - 1:
                zp = model.next(zp, a, ep)
    zs, es = z.repeat_interleave(S, 0), e.repeat_interleave(S, 0)
    mean = torch.zeros(B, H, A)
    if prev_mean is not None:
        mean[:, :-1] = prev_mean[:, 1:]
    std = torch.full((B, H, A), cfg.max_std)
    for _ in range(cfg.iterations):
        noise = torch.randn(B, S - P, H, A)
        actions[:, P:] = (mean.unsqueeze(1) + std.unsqueeze(1) * noise).clamp(-1, 1)
        score = _score(model, zs, es, actions.view(B * S, H, A), gamma).view(B, S).nan_to_num(0.0)
        top, idx = score.topk(K, dim=1)
        elite = torch.gather(actions, 1, idx[:, :, None, None].expand(-1, -1, H, A))
        best = top.max(1, keepdim=True).values
        # softmax and exp / sum differ in the last bit: each form stays with the agent whose runs were made
        # with it, so committed runs replay bit for bit
        if cfg.normalise:
            w = torch.softmax(
                (top - best) / (cfg.temperature * (best - top.min(1, keepdim=True).values).clamp_min(1e-6)), 1
            )
        else:
            w = torch.exp((top - best) / cfg.temperature)
            w = w / w.sum(1, keepdim=True)
        mean = (w[:, :, None, None] * elite).sum(1)
        std = (w[:, :, None, None] * (elite - mean.unsqueeze(1)) ** 2).sum(1).sqrt().clamp(cfg.min_std, cfg.max_std)
    if not draw:
        return mean[:, 0].clamp(-1, 1), mean
    pick = torch.multinomial(w, 1).squeeze(1)
    a = elite[torch.arange(B), pick, 0] + std[:, 0] * torch.randn(B, A)
    return a.clamp(-1, 1), mean


def _score(model: PlanModel, z: torch.Tensor, e: torch.Tensor, actions: torch.Tensor, gamma: float) -> torch.Tensor:
    total, discount = torch.zeros(z.shape[0]), 1.0
    for t in range(actions.shape[1]):
        a = actions[:, t]
        total = total + discount * model.reward(z, a, e)
        z = model.next(z, a, e)
        discount *= gamma
    return total + discount * model.terminal(z, e)
