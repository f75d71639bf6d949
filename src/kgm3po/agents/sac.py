"""SAC (Haarnoja et al. 2018) with DrQ's image augmentation (Kostrikov, Yarats, Fergus, ICLR 2021) on the shared
encoders, single- and multi-task.

Networks. The critic owns the shared ``ObservationEncoder`` (image CNN, scene-graph GNN when the obs has a
graph, goal text projection, raw proprio) and twin Q MLPs on ``[s ‖ task one-hot ‖ a]``; its target copy
(encoder included) follows by Polyak averaging. The actor, a tanh-squashed Gaussian MLP on ``[s ‖ task]``,
reads the critic encoder's features detached (the SAC-AE / DrQ convention): only the critic loss trains the
encoder, and so the GNN. The task one-hot is always concatenated (with ``--task all`` this is MT-SAC). The
temperature is learned (log α, target entropy −|A|). Targets bootstrap through truncation (``1 − terminated``
only); the next action comes from the actor on the online encoder's features, its Q from the target (DrQ).
The actor step reuses the (detached) features of the critic step's forward pass instead of recomputing them
after the critic update as DrQ does: one encoder pass fewer per actor step.

Defaults and their sources:

* SAC paper: γ 0.99, Adam lr 3e-4 for critic, actor and temperature, target entropy −|A|, 256-wide MLPs
  with two hidden layers (here the LayerNorm + Mish ``mlp`` the other agents use).
* DrQ: random shift by up to ±4 px (edge-replicated pad 4, per-sample random 64×64 crop) of obs and next obs
  in the critic update, none when acting; initial temperature 0.1; τ 0.01 for critic and encoder; actor and
  temperature updated every 2nd gradient step, target every 2nd; log-std squashed into [−10, 2].
* Batch 128 (SAC-AE; SAC uses 256, DrQ 512): the CNN's backward pass dominates a CPU step, and 256 costs
  2.3× as much (measured: 580 ms).
* Warm-up ``learning_starts`` 5,000 env steps of uniform-random actions, no gradient steps (SAC and DrQ use
  1,000–10,000).
* Update-to-data ratio ``utd`` 1/32 gradient steps per env step (SAC: 1). ``update`` stores the T×N
  transitions of a rollout, then runs ``round(utd × T × N)`` gradient steps, carrying the remainder; with the
  trainer's 8 envs × ``rollout`` 8 that is 2 steps per update. Sized so that a gradient step through the
  image (and graph) encoder at batch 128 fits a 2-core budget: a 300k-step run at 1/32 is 9,375 gradient
  steps (the measured cost per step: BENCHMARKS.md, "Baseline agents: cost"). Raise ``utd`` where compute allows.
* Replay: ``torchrl.data.ReplayBuffer`` on a ``LazyTensorStorage`` of 100k transitions (SAC: 1M). Stored
  compactly: graph node features and the goal embedding in float16, edge masks bit-packed, ``goal_node``
  int16. Bytes per transition (obs and next obs): 52,765 with the graph (84,140 if stored as observed) and
  26,361 camera only, so a full default buffer takes 5.3 GB / 2.6 GB (allocated page by page as it fills).

Resume: the replay buffer is not checkpointed (GBs). After loading a checkpoint the agent acts with its
current policy (the warm-up, counted in env steps, is over) and makes no gradient step until the buffer holds
``learning_starts`` transitions again. Uniform-random actions would spend those env steps on data far from
what the policy now does; refilling with the policy keeps the buffer close to the one it lost, whose recent
part it also generated.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, replace
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from tensordict import TensorDict
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer

from kgm3po.agents.base import AgentConfig
from kgm3po.agents.common import mlp, random_shift, squashed_gaussian
from kgm3po.agents.replay import CompactObs, mean_metrics
from kgm3po.agents.rollout import Rollout, flatten
from kgm3po.models import EncoderConfig, ObservationEncoder, encoder_config
from kgm3po.settings import Bounds


@dataclass(frozen=True)
class SACConfig(AgentConfig):
    """SAC hyperparameters (sources in the module docstring)."""

    rollout: int = 8
    """Steps per env between update rounds."""
    gamma: float = 0.99
    """Discount."""
    tau: float = 0.01
    """Polyak rate of the target critic, encoder included (DrQ)."""
    lr: float = 3e-4
    """Adam learning rate of critic, actor and temperature (SAC)."""
    batch_size: int = 128
    """Transitions per gradient step."""
    utd: float = 1 / 32
    """Gradient steps per env step (update-to-data ratio), sized for a 2-core CPU."""
    learning_starts: int = 5000
    """Env steps of uniform-random actions before the first gradient step; after a resume, transitions to
    refill (with the current policy) before gradient steps resume."""
    capacity: int = 100_000
    """Replay capacity in transitions."""
    actor_every: int = 2
    """Gradient steps between actor and temperature updates (DrQ)."""
    target_every: int = 2
    """Gradient steps between target-critic updates (DrQ)."""
    init_temperature: float = 0.1
    """Initial α (DrQ)."""
    target_entropy: float | None = None
    """Entropy target of the temperature loss; None: −|A| (SAC)."""
    log_std_min: float = -10.0
    """Lower bound of the actor's log-std (DrQ)."""
    log_std_max: float = 2.0
    """Upper bound of the actor's log-std (DrQ)."""
    hidden: int = 256
    """Width of the Q and policy MLPs (SAC)."""
    augment: bool = True
    """Random-shift augmentation of ``rgb`` in the critic update (DrQ)."""
    shift_pad: int = 4
    """Maximum shift in pixels (DrQ's pad)."""
    max_grad_norm: float = 0.0
    """Clip the critic's gradient norm to this (0: no clipping, as in SAC and DrQ; the norm is logged)."""
    encoder: str = "default"
    """Preset of the shared encoder (``kgm3po.models.ENCODER_PRESETS``)."""

    bounds: ClassVar[Bounds] = {
        **AgentConfig.bounds,
        "tau": (1e-6, 1.0),
        "lr": (0.0, None),
        "batch_size": (1, None),
        "utd": (0.0, None),
        "learning_starts": (0, None),
        "capacity": (1, None),
        "actor_every": (1, None),
        "target_every": (1, None),
        "init_temperature": (0.0, None),
        "hidden": (1, None),
        "shift_pad": (0, None),
        "max_grad_norm": (0.0, None),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.capacity < self.learning_starts:
            raise ValueError(f"capacity {self.capacity} must be >= learning_starts {self.learning_starts}")


class Critic(nn.Module):
    """The shared encoder and twin Q heads on ``[s ‖ task ‖ a]``."""

    def __init__(
        self, obs_space: gym.spaces.Dict, action_dim: int, num_tasks: int, hidden: int, encoder: EncoderConfig
    ) -> None:
        super().__init__()
        self.encoder = ObservationEncoder(obs_space, encoder)
        self.num_tasks = num_tasks
        """Task slots read from the one-hot (tasks registered later sit beyond them)."""
        self.feature_dim = self.encoder.out_dim + num_tasks
        self.q1 = mlp(self.feature_dim + action_dim, hidden, 1)
        self.q2 = mlp(self.feature_dim + action_dim, hidden, 1)

    def features(self, obs: dict) -> torch.Tensor:
        """``x = [s ‖ task one-hot]`` of a batch."""
        return torch.cat([self.encoder(obs), obs["task_id"][..., : self.num_tasks].float()], -1)

    def q(self, x: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        xa = torch.cat([x, action], -1)
        return self.q1(xa).squeeze(-1), self.q2(xa).squeeze(-1)


class Actor(nn.Module):
    """Gaussian policy head on the (detached) critic features; log-std squashed into its bounds (DrQ)."""

    def __init__(self, feature_dim: int, action_dim: int, hidden: int, log_std_min: float, log_std_max: float) -> None:
        super().__init__()
        self.net = mlp(feature_dim, hidden, 2 * action_dim)
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, log_std) of the pre-tanh Gaussian."""
        mean, raw = self.net(x).chunk(2, -1)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(raw) + 1)
        return mean, log_std


class SAC:
    """SAC for a batch of envs: acts, stores every rollout in replay, and takes ``utd`` gradient steps per env step."""

    name = "sac"
    collector = "vector"

    def __init__(self, obs_space: gym.spaces.Dict, action_dim: int, num_tasks: int, cfg: SACConfig) -> None:
        self.cfg = cfg
        self.action_dim = action_dim
        self.use_graph = "graph" in obs_space.spaces
        enc = replace(encoder_config(cfg.encoder), use_graph=self.use_graph)
        self.critic = Critic(obs_space, action_dim, num_tasks, cfg.hidden, enc)
        self.view = self.critic.encoder.view
        """``rgb``, or ``state`` in the privileged regime (no image: nothing to augment)."""
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor = Actor(self.critic.feature_dim, action_dim, cfg.hidden, cfg.log_std_min, cfg.log_std_max)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(cfg.init_temperature)))
        self.target_entropy = -float(action_dim) if cfg.target_entropy is None else cfg.target_entropy
        self.critic_optim = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr)
        self.actor_optim = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.alpha_optim = torch.optim.Adam([self.log_alpha], lr=cfg.lr)
        self.compact = CompactObs(obs_space, self.view)
        self.buffer = ReplayBuffer(storage=LazyTensorStorage(cfg.capacity))
        self.env_steps = 0
        """Transitions received by ``update`` (checkpointed; ends the warm-up)."""
        self.grad_steps = 0
        self.utd_debt = 0.0
        """Fractional gradient steps carried to the next update."""
        self.progress = 0.0

    @property
    def warming_up(self) -> bool:
        return self.env_steps < self.cfg.learning_starts

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    # ---------------------------------------------------------------- acting
    @torch.no_grad()
    def act(
        self, obs: dict[str, torch.Tensor], deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> tuple[np.ndarray, dict[str, torch.Tensor]]:
        """Uniform-random actions (from ``rng``) during the warm-up, else a policy sample; ``deterministic``
        (evaluation) always gives ``tanh(mean)``. No extras: the replay holds what the update needs."""
        n = len(obs["proprio"])
        if self.warming_up and not deterministic:
            rng = np.random.default_rng() if rng is None else rng
            return rng.uniform(-1.0, 1.0, (n, self.action_dim)), {}
        action, _ = squashed_gaussian(*self.actor(self.critic.features(obs)), deterministic=deterministic)
        return action.numpy().astype(np.float64), {}

    # ---------------------------------------------------------------- replay
    def pack(self, obs: dict) -> dict:
        """A batch of observations in its storage form (``kgm3po.agents.replay.CompactObs``)."""
        return self.compact.pack(obs)

    def unpack(self, stored: Any) -> dict:
        """Inverse of ``pack`` on a sampled batch (a TensorDict or dict)."""
        return self.compact.unpack(stored)

    def store(self, ro: Rollout) -> None:
        """Add the rollout's T×N transitions to the replay buffer (copied: the rollout's storage is reused)."""
        n = ro.T * ro.N
        td = TensorDict(
            {
                "obs": self.pack(flatten(ro.obs)),
                "next_obs": self.pack(flatten(ro.next_obs)),
                "action": ro.actions.reshape(n, -1),
                "reward": ro.rewards.reshape(n),
                "terminated": ro.terminated.reshape(n) > 0,
            },
            batch_size=[n],
        )
        self.buffer.extend(td)

    def bytes_per_transition(self) -> int:
        """Storage bytes of one transition (0 before the first ``store``)."""
        if len(self.buffer) == 0:
            return 0
        storage = self.buffer.storage._storage
        return sum(t.element_size() * t[0].numel() for t in storage.values(include_nested=True, leaves_only=True))

    # ---------------------------------------------------------------- learning
    def update(self, ro: Rollout) -> dict[str, float]:
        """Store the rollout, then ``round(utd × T × N)`` gradient steps (none while the buffer holds fewer than
        ``learning_starts`` transitions)."""
        c = self.cfg
        n = ro.T * ro.N
        self.store(ro)
        self.env_steps += n
        steps = 0
        if len(self.buffer) >= max(c.learning_starts, 1):
            self.utd_debt += c.utd * n
            steps = math.floor(self.utd_debt + 0.5)
            self.utd_debt -= steps
        out = mean_metrics(self.gradient_step, steps)
        out.update(buffer_size=float(len(self.buffer)), grad_steps=float(self.grad_steps), alpha=self.alpha)
        return out

    def gradient_step(self) -> dict[str, float]:
        """One critic step on a sampled batch; every ``actor_every`` steps an actor and temperature step on the
        same (detached) features, every ``target_every`` steps a Polyak update of the target critic."""
        c = self.cfg
        batch = self.buffer.sample(c.batch_size)
        obs, next_obs = self.unpack(batch["obs"]), self.unpack(batch["next_obs"])
        if c.augment and self.view == "rgb":
            obs["rgb"] = random_shift(obs["rgb"], c.shift_pad)
            next_obs["rgb"] = random_shift(next_obs["rgb"], c.shift_pad)
        target = self.td_target(next_obs, batch["reward"], batch["terminated"])
        feat = self.critic.features(obs)
        q1, q2 = self.critic.q(feat, batch["action"])
        critic_loss = F.mse_loss(q1, target) + F.mse_loss(q2, target)
        self.critic_optim.zero_grad(set_to_none=True)
        critic_loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.critic.parameters(), c.max_grad_norm or math.inf)
        self.critic_optim.step()
        self.grad_steps += 1
        out = {
            "critic_loss": critic_loss.item(),
            "q_mean": q1.mean().item(),
            "target_q_mean": target.mean().item(),
            "grad_norm": float(grad_norm),
        }
        if self.grad_steps % c.actor_every == 0:
            out.update(self.actor_step(feat.detach()))
        if self.grad_steps % c.target_every == 0:
            self.update_target()
        return out

    @torch.no_grad()
    def td_target(self, next_obs: dict, reward: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
        """``r + γ (1 − terminated) (min Q_targ(s', a') − α log π(a'|s'))``, ``a' ~ π(s')`` on the online
        encoder's features of ``s'`` and Q on the target's (DrQ); truncation bootstraps."""
        next_action, next_logp = squashed_gaussian(*self.actor(self.critic.features(next_obs)))
        tq1, tq2 = self.critic_target.q(self.critic_target.features(next_obs), next_action)
        soft_q = torch.min(tq1, tq2) - self.log_alpha.exp() * next_logp
        return reward + self.cfg.gamma * (1.0 - terminated.float()) * soft_q

    def actor_step(self, feat: torch.Tensor) -> dict[str, float]:
        """Policy loss ``α log π(a|x) − min Q(x, a)`` and temperature loss on features ``x`` (detached from the
        encoder: this step never changes it). Only the actor's and α's optimisers step."""
        action, logp = squashed_gaussian(*self.actor(feat))
        q1, q2 = self.critic.q(feat, action)
        actor_loss = (self.log_alpha.exp().detach() * logp - torch.min(q1, q2)).mean()
        self.actor_optim.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optim.step()
        alpha_loss = (self.log_alpha.exp() * (-logp.detach() - self.target_entropy)).mean()
        self.alpha_optim.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_optim.step()
        return {"actor_loss": actor_loss.item(), "alpha_loss": alpha_loss.item(), "entropy": -logp.mean().item()}

    @torch.no_grad()
    def update_target(self) -> None:
        for p, tp in zip(self.critic.parameters(), self.critic_target.parameters(), strict=True):
            tp.lerp_(p, self.cfg.tau)

    # ---------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Networks, target, optimisers, log α and counters; not the replay buffer (see the module docstring)."""
        return {
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor": self.actor.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "critic_optim": self.critic_optim.state_dict(),
            "actor_optim": self.actor_optim.state_dict(),
            "alpha_optim": self.alpha_optim.state_dict(),
            "env_steps": self.env_steps,
            "grad_steps": self.grad_steps,
            "utd_debt": self.utd_debt,
            "config": asdict(self.cfg),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor.load_state_dict(state["actor"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.critic_optim.load_state_dict(state["critic_optim"])
        self.actor_optim.load_state_dict(state["actor_optim"])
        self.alpha_optim.load_state_dict(state["alpha_optim"])
        self.env_steps = int(state["env_steps"])
        self.grad_steps = int(state["grad_steps"])
        self.utd_debt = float(state["utd_debt"])
