"""M3PO's implicit world model on the fused state (docs/architecture.md §7): one screen, size presets by name.
TD-MPC2 (``tdmpc2.py``) builds on the same ``LatentModel``.

s  = ObservationEncoder(obs)              image CNN (+ scene-graph GNN) + text + proprio
e  = task embedding (nn.Embedding, max-norm 1), from the obs's task one-hot
m  = GRU(s, m_prev)  optional recurrent memory over the fused state, zero at episode starts
z  = h(s, e)  or  h(s, m, e)  SimNorm latent        z' = d(z, a, e)   SimNorm latent
r  = R(z, a, e)     two-hot symlog        v  = V(z, e)      two-hot symlog
pi(a | z, e) = N(tanh(mu(z, e)), exp(log_std))   log_std a free parameter per action dimension, or that
               parameter plus a head sigma(z, e) (``state_std``)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import torch
from torch import nn

from kgm3po.agents.common import SimNorm, TwoHot, mlp
from kgm3po.agents.rollout import flatten
from kgm3po.models import EncoderConfig, ObservationEncoder
from kgm3po.settings import unknown
from kgm3po.sim.controller import GRIPPER


@dataclass(frozen=True)
class ModelSize:
    """Widths of the world model; the defaults are the ``cpu`` preset."""

    latent: int = 64
    """Latent width (a multiple of ``simnorm_group``)."""
    hidden: int = 128
    """Hidden width of every head."""
    task_dim: int = 16
    """Learned task-embedding width."""
    simnorm_group: int = 8
    """SimNorm group size."""


MODEL_SIZES = {
    "tiny": ModelSize(latent=32, hidden=64, task_dim=8),
    "cpu": ModelSize(),
    "medium": ModelSize(latent=128, hidden=256),
    "base": ModelSize(latent=256, hidden=512, task_dim=32),
}
"""As every agent's size table: ``tiny`` for tests, ``cpu`` the default (what a 2-core ``cpu``-budget run
trains), then wider ones; ``base`` is TD-MPC2-like, for a GPU."""


def model_size(name: str) -> ModelSize:
    if name not in MODEL_SIZES:
        raise unknown("model size", name, MODEL_SIZES, "sizes")
    return MODEL_SIZES[name]


class LatentModel(nn.Module):
    """What M3PO's and TD-MPC2's models share: the observation encoder, the task embedding, the SimNorm latent
    encoder ``h``, the latent dynamics ``d`` and the two-hot reward head ``R``, all conditioned on the task."""

    def __init__(
        self,
        obs_space: gym.spaces.Dict,
        action_dim: int,
        num_tasks: int,
        size: ModelSize,
        encoder: EncoderConfig,
        bins: TwoHot,
        enc_hidden: int | None = None,
        enc_layers: int = 2,
        memory: int = 0,
    ) -> None:
        """``enc_hidden`` / ``enc_layers``: width and hidden-layer count of ``h`` (default: the heads' width, 2);
        ``memory``: width of a GRU over the fused state whose output ``h`` also reads (0: none)."""
        super().__init__()
        self.action_dim = action_dim
        self.obs_encoder = ObservationEncoder(obs_space, encoder)
        self.task_emb = nn.Embedding(num_tasks, size.task_dim, max_norm=1.0)
        L, H, E, A = size.latent, size.hidden, size.task_dim, action_dim
        s_dim = self.obs_encoder.out_dim
        self.memory = nn.GRUCell(s_dim, memory) if memory else None
        self.h = mlp(s_dim + memory + E, enc_hidden or H, L, enc_layers, out_act=SimNorm(size.simnorm_group))
        self.d = mlp(L + A + E, H, L, out_act=SimNorm(size.simnorm_group))
        self.R = mlp(L + A + E, H, bins.bins)
        self.bins = bins
        nn.init.zeros_(self.R[-1].weight)  # every reward prediction starts at zero
        nn.init.zeros_(self.R[-1].bias)

    def task(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.task_emb(obs["task_id"][..., : self.task_emb.num_embeddings].argmax(-1))

    def encode(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(z, e) of a batch of observations (a model without memory)."""
        e = self.task(obs)
        return self.h(torch.cat([self.obs_encoder(obs), e], -1)), e

    def encode_step(
        self, obs: dict[str, torch.Tensor], m: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(z, e, m') of a batch of observations and the memory ``m`` (B, M) before them."""
        s, e = self.obs_encoder(obs), self.task(obs)
        m = self.memory(s, m)  # type: ignore[misc]
        return self.h(torch.cat([s, m, e], -1)), e, m

    def encode_sequence(
        self, obs: dict[str, torch.Tensor], m0: torch.Tensor, starts: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(z, e, m) of (T, n) sequences of observations, each (T, n, ·): the memory enters step 0 as ``m0``
        (n, M) and is zeroed where ``starts`` (T, n) marks an episode's first step; gradients flow through the
        whole sequence."""
        T, n = starts.shape
        flat = flatten(obs)
        s, e = self.obs_encoder(flat).view(T, n, -1), self.task(flat).view(T, n, -1)
        m, out = m0, []
        for t in range(T):
            m = self.memory(s[t], m * (1.0 - starts[t, :, None]))  # type: ignore[misc]
            out.append(m)
        mem = torch.stack(out)
        return self.h(torch.cat([s, mem, e], -1)), e, mem

    def next(self, z: torch.Tensor, a: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        return self.d(torch.cat([z, a, e], -1))

    def reward_logits(self, z: torch.Tensor, a: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        return self.R(torch.cat([z, a, e], -1))

    def reward(self, z: torch.Tensor, a: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        return self.bins.value(self.reward_logits(z, a, e))


class WorldModel(LatentModel):
    """M3PO's model: the shared latent pieces plus a two-hot state value ``V`` and a Gaussian policy."""

    def __init__(
        self,
        obs_space: gym.spaces.Dict,
        action_dim: int,
        num_tasks: int,
        size: ModelSize,
        encoder: EncoderConfig,
        bins: TwoHot,
        log_std_init: float = -0.5,
        memory: int = 0,
        gripper_std_min: float = 0.0,
        state_std: bool = False,
    ) -> None:
        """``gripper_std_min``: a floor on the policy's standard deviation for the gripper command (0: none).
        ``state_std``: the log standard deviation also depends on the state, through a head that starts at zero."""
        super().__init__(obs_space, action_dim, num_tasks, size, encoder, bins, memory=memory)
        L, H, E, A = size.latent, size.hidden, size.task_dim, action_dim
        self.V = mlp(L + E, H, bins.bins)
        self.mu = mlp(L + E, H, A)
        self.log_std = nn.Parameter(torch.full((A,), log_std_init))
        self.sigma: nn.Sequential | None = None
        if state_std:  # built only when asked, so that runs without it draw the same initial weights as before
            self.sigma = mlp(L + E, H, A)
            nn.init.zeros_(self.sigma[-1].weight)  # every state starts at the shared log_std
            nn.init.zeros_(self.sigma[-1].bias)
        if gripper_std_min > 0 and A <= GRIPPER:
            raise ValueError(f"gripper_std_min needs the gripper command at action entry {GRIPPER}; actions have {A}")
        self.gripper_log_std_min = math.log(gripper_std_min) if gripper_std_min > 0 else None
        nn.init.zeros_(self.V[-1].weight)  # every value prediction starts at zero
        nn.init.zeros_(self.V[-1].bias)
        with torch.no_grad():  # a near-zero initial policy mean: the untrained arm holds still (as in ActorCritic)
            self.mu[-1].weight.mul_(0.01)
            self.mu[-1].bias.zero_()

    def value_logits(self, z: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        return self.V(torch.cat([z, e], -1))

    def value(self, z: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        return self.bins.value(self.value_logits(z, e))

    def policy(self, z: torch.Tensor, e: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, log_std) of the Gaussian policy."""
        x = torch.cat([z, e], -1)
        mean = torch.tanh(self.mu(x))
        log_std = self.log_std if self.sigma is None else self.log_std + self.sigma(x)
        log_std = log_std.clamp(-5.0, 1.0)
        if self.gripper_log_std_min is not None:  # the floor holds the gripper's exploration open
            grip = log_std[..., GRIPPER : GRIPPER + 1].clamp(min=self.gripper_log_std_min)
            log_std = torch.cat([log_std[..., :GRIPPER], grip, log_std[..., GRIPPER + 1 :]], -1)
        return mean, log_std.expand_as(mean)

    def mean_logits(self, z: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        """The policy mean before its tanh (what ``M3POConfig.mean_reg`` keeps out of saturation)."""
        return self.mu(torch.cat([z, e], -1))

    def prior(self, z: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        """A policy sample clamped to [-1, 1] (the planner's prior)."""
        mean, log_std = self.policy(z, e)
        return (mean + log_std.exp() * torch.randn_like(mean)).clamp(-1, 1)

    def terminal(self, z: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        """The state value (what the planner adds after its horizon)."""
        return self.value(z, e)
