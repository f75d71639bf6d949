"""The model-free actor-critic of PPO and IMPALA on the shared encoder, plus their shared pieces.

``s = ObservationEncoder(obs)`` (image CNN, scene-graph GNN when the obs has a graph, text, normalised
proprio), then the task — a one-hot concatenated to ``s`` (MT-PPO, docs/architecture.md §8) or a learned embedding
(IMPALA) — then a policy head ``N(tanh(mu(x)), exp(log_std))`` and a value head ``V(x)``, both MLPs on the same
``x = [s ‖ task]``, so the policy and value losses both reach the encoder (and the GNN).
"""

from __future__ import annotations

import gymnasium as gym
import torch
from torch import nn

from kgm3po.agents.common import RunningNorm, gaussian_log_prob, mlp
from kgm3po.models import EncoderConfig, ObservationEncoder


class ActorCritic(nn.Module):
    """Shared encoder, task conditioning, Gaussian policy and scalar value."""

    def __init__(
        self,
        obs_space: gym.spaces.Dict,
        action_dim: int,
        num_tasks: int,
        hidden: int = 256,
        task_embedding: int = 0,
        log_std_init: float = -0.5,
        normalize_obs: bool = True,
    ) -> None:
        """``task_embedding`` 0 concatenates the task one-hot; > 0 learns an embedding of that width (max-norm 1)."""
        super().__init__()
        self.num_tasks = num_tasks
        self.encoder = ObservationEncoder(obs_space, EncoderConfig(use_graph="graph" in obs_space.spaces))
        self.norm = RunningNorm(self.encoder.proprio_dim) if normalize_obs else None
        self.task_emb = nn.Embedding(num_tasks, task_embedding, max_norm=1.0) if task_embedding else None
        width = self.encoder.out_dim + (task_embedding or num_tasks)
        self.mu = mlp(width, hidden, action_dim)
        self.v = mlp(width, hidden, 1)
        # a near-zero initial mean: the untrained policy holds the arm still (zero action) instead of driving it
        # along one random direction into the table (CleanRL scales the actor's last layer by 0.01 likewise)
        with torch.no_grad():
            self.mu[-1].weight.mul_(0.01)
            self.mu[-1].bias.zero_()
        self.log_std = nn.Parameter(torch.full((action_dim,), log_std_init))

    def normalize(self, obs: dict) -> dict:
        return obs if self.norm is None else {**obs, "proprio": self.norm(obs["proprio"])}

    def features(self, obs: dict) -> torch.Tensor:
        """``x = [s ‖ task]`` of a batch."""
        task = obs["task_id"][..., : self.num_tasks].float()  # tasks registered later sit beyond the slots
        t = self.task_emb(task.argmax(-1)) if self.task_emb is not None else task
        return torch.cat([self.encoder(self.normalize(obs)), t], -1)

    def forward(self, obs: dict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(mean, log_std, value) of a batch."""
        x = self.features(obs)
        mean = torch.tanh(self.mu(x))
        return mean, self.log_std.clamp(-5.0, 1.0).expand_as(mean), self.v(x).squeeze(-1)


def sample(model: ActorCritic, obs: dict, deterministic: bool) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(unclipped action, its log-probability, value) of a batch: the mean when ``deterministic``."""
    mean, log_std, value = model(obs)
    raw = mean if deterministic else mean + log_std.exp() * torch.randn_like(mean)
    return raw, gaussian_log_prob(raw, mean, log_std), value


def explained_variance(target: torch.Tensor, prediction: torch.Tensor) -> float:
    """1 - Var(target - prediction) / Var(target) (0 when the target is constant)."""
    var = target.var()
    return float(1 - (target - prediction).var() / var) if var > 0 else 0.0
