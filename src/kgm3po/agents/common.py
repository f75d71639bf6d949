"""Pieces the agents share: MLPs, SimNorm, symlog two-hot regression, Gaussian and tanh-squashed policy heads,
DrQ's random-shift augmentation, schedules, running scales and observation normalisation."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn


class Mish(nn.Mish):
    """``nn.Mish``, computed as ``x * n (n + 2) / (n (n + 2) + 2)`` with ``n = exp(x)`` when no gradient is
    needed: the same function (tanh(softplus(x)) rewritten; max difference ~1e-6), faster than aten's on
    CPU builds, where it dominates an MPPI plan. Training keeps aten's forward and backward."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled() and x.requires_grad:
            return super().forward(x)
        n = torch.exp(x.clamp(max=20.0))
        p = n * (n + 2.0)
        return x * p / (p + 2.0)


def mlp(inp: int, hidden: int, out: int, layers: int = 2, out_act: nn.Module | None = None) -> nn.Sequential:
    """``layers`` x (Linear -> LayerNorm -> Mish), then a Linear to ``out`` (TD-MPC2's layer recipe)."""
    mods: list[nn.Module] = []
    d = inp
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.LayerNorm(hidden), Mish()]
        d = hidden
    mods.append(nn.Linear(d, out))
    if out_act is not None:
        mods.append(out_act)
    return nn.Sequential(*mods)


class SimNorm(nn.Module):
    """Softmax over groups of ``group`` latent dimensions (simplicial normalisation)."""

    def __init__(self, group: int = 8) -> None:
        super().__init__()
        self.group = group

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        return F.softmax(x.view(*shape[:-1], -1, self.group), dim=-1).view(shape)


def symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(x.abs())


def symexp(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.expm1(x.abs())


class TwoHot(nn.Module):
    """Two-hot regression over ``bins`` evenly spaced bins in symlog space on [vmin, vmax]."""

    def __init__(self, bins: int = 101, vmin: float = -10.0, vmax: float = 10.0) -> None:
        super().__init__()
        self.bins, self.vmin, self.vmax = bins, vmin, vmax
        self.register_buffer("support", torch.linspace(vmin, vmax, bins), persistent=False)

    def target(self, y: torch.Tensor) -> torch.Tensor:
        """(…,) values -> (…, bins) two-hot probabilities of symlog(y)."""
        x = symlog(y).clamp(self.vmin, self.vmax)
        pos = (x - self.vmin) / (self.vmax - self.vmin) * (self.bins - 1)
        lo = pos.floor().long().clamp(0, self.bins - 1)
        hi = (lo + 1).clamp(max=self.bins - 1)
        w_hi = pos - lo.float()
        out = torch.zeros(*y.shape, self.bins, device=y.device)
        out.scatter_(-1, lo.unsqueeze(-1), (1 - w_hi).unsqueeze(-1))
        out.scatter_add_(-1, hi.unsqueeze(-1), w_hi.unsqueeze(-1))
        return out

    def value(self, logits: torch.Tensor) -> torch.Tensor:
        """(…, bins) logits -> (…,) expected value, back from symlog space."""
        return symexp((F.softmax(logits, -1) * self.support).sum(-1))

    def loss(self, logits: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Cross-entropy against the two-hot target, per element."""
        return -(self.target(y) * F.log_softmax(logits, -1)).sum(-1)


def gaussian_log_prob(action: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Sum over action dimensions of the diagonal Gaussian log-density."""
    var = torch.exp(2 * log_std)
    return (-((action - mean) ** 2) / (2 * var) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    return (log_std + 0.5 * math.log(2 * math.pi * math.e)).sum(-1)


def linear_schedule(start: float, end: float, fraction: float, progress: float) -> float:
    """``start`` -> ``end`` linearly over the first ``fraction`` of training (``progress`` in [0, 1])."""
    if fraction <= 0:
        return end
    return start + (end - start) * min(progress / fraction, 1.0)


class RunningScale:
    """Exponential moving average of the mean absolute value of a signal (for the exploration bonus)."""

    def __init__(self, decay: float = 0.99) -> None:
        self.decay, self.value, self.initialised = decay, 1.0, False

    def update(self, x: torch.Tensor) -> float:
        m = float(x.abs().mean())
        self.value = m if not self.initialised else self.decay * self.value + (1 - self.decay) * m
        self.initialised = True
        return self.value

    def state_dict(self) -> dict:
        return {"value": self.value, "initialised": self.initialised}

    def load_state_dict(self, state: dict) -> None:
        self.value, self.initialised = float(state["value"]), bool(state["initialised"])


class RunningNorm(nn.Module):
    """Running mean / variance of a feature vector (parallel Welford); its state lives in buffers, so it is
    checkpointed with the model. ``update`` is called on training batches, ``forward`` normalises."""

    def __init__(self, dim: int, clip: float = 10.0, eps: float = 1e-8) -> None:
        super().__init__()
        self.clip, self.eps = clip, eps
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.tensor(eps, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, x.shape[-1]).double()
        n, mean, var = x.shape[0], x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = mean - self.mean.double()
        new_mean = self.mean.double() + delta * n / total
        m2 = self.var.double() * self.count + var * n + delta**2 * self.count * n / total
        self.mean.copy_(new_mean.float())
        self.var.copy_((m2 / total).float())
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x.float() - self.mean) / torch.sqrt(self.var + self.eps)).clamp(-self.clip, self.clip)


def random_shift(rgb: torch.Tensor, pad: int = 4) -> torch.Tensor:
    """Translate each image of ``rgb`` (B, C, H, W) by its own random integer offset in [−pad, pad]² with edge
    replication — the same as replicate-padding by ``pad`` and cropping H×W at a random corner (DrQ). Any
    dtype; one gather of clamped pixel indices, no per-sample loop."""
    B, C, H, W = rgb.shape
    dy = torch.randint(-pad, pad + 1, (B, 1, 1), device=rgb.device)
    dx = torch.randint(-pad, pad + 1, (B, 1, 1), device=rgb.device)
    rows = (torch.arange(H, device=rgb.device).view(1, H, 1) + dy).clamp(0, H - 1)
    cols = (torch.arange(W, device=rgb.device).view(1, 1, W) + dx).clamp(0, W - 1)
    idx = (rows * W + cols).view(B, 1, H * W).expand(B, C, H * W)
    return rgb.reshape(B, C, H * W).gather(2, idx).view(B, C, H, W)


def squashed_gaussian(
    mean: torch.Tensor, log_std: torch.Tensor, deterministic: bool = False
) -> tuple[torch.Tensor, torch.Tensor]:
    """``a = tanh(u)``, ``u ~ N(mean, exp(log_std))`` (reparameterised; ``u = mean`` when deterministic), and
    ``log π(a)`` = Gaussian log-density of ``u`` − Σ log(1 − tanh²u), the latter in the stable form
    ``2 (log 2 − u − softplus(−2u))``."""
    u = mean if deterministic else mean + log_std.exp() * torch.randn_like(mean)
    correction = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
    return torch.tanh(u), gaussian_log_prob(u, mean, log_std) - correction.sum(-1)
