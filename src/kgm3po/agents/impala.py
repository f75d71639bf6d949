"""IMPALA (Espeholt et al. 2018): an actor-learner actor-critic corrected for policy lag by V-trace.

Ray actors (``kgm3po.train.ray_collect``) step their own envs with copies of the policy and return unrolls
with the behaviour policy's log-probabilities; this learner batches unrolls from every actor and takes one
gradient step on them, with V-trace targets ``vs`` and importance-weighted policy-gradient advantages
``ρ_t (r_t + γ vs_{t+1} - V(x_t))``. Multi-task through a learned task embedding (docs/architecture.md §8) on
the shared encoder; the policy is the Gaussian head of ``ActorCritic``.

Defaults and their sources:

- V-trace ``ρ̄ = c̄ = 1``, ``λ = 1``, discount 0.99, baseline cost 0.5, gradient-norm clip 40: the paper
  (§4, Atari / DMLab hyperparameter tables).
- RMSProp, learning rate 6e-4 annealed linearly to 0, decay (alpha) 0.99, ε 0.01, momentum 0: the paper's
  Atari table. The losses are summed over the batch, as in the paper's reference implementation
  (``scalable_agent``), which is the scale those ε and clip values were set for.
- Unroll 32 (paper: 20 on Atari, 100 on DMLab): a whole 24-step episode of most tasks fits in one unroll, so
  the V-trace targets usually reach the episode's end instead of leaning on the bootstrap, while the unrolls
  stay short enough that the actors pick up new weights often (2 actors x 4 envs x 32 = 256 steps per update).
- Entropy cost 1e-3 (paper: 0.01 for Atari's categorical policies, 0.0033 on DMLab): the Gaussian's entropy
  is unbounded in its state-independent log-std and its gradient is 1 per action dimension for every sample,
  so the Atari cost would mostly inflate the action noise; continuous-control PPO uses 0 (CleanRL).
- 2 actors (one per core of the reference 2-core machine), learner batch = all actors' unrolls, task embedding
  16 (max-norm 1), MLP width 256, log-std init -0.5 and running proprio normalisation as in the PPO baseline.

The action is sampled unclipped (its log-probability is the behaviour log-probability) and clipped to [-1, 1]
for the env. The running proprio normalisation is updated by the learner after each step and shipped to the
actors with the weights (``policy_state``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from kgm3po.agents.actor_critic import ActorCritic, explained_variance, sample
from kgm3po.agents.base import AgentConfig
from kgm3po.agents.common import gaussian_entropy, gaussian_log_prob
from kgm3po.agents.returns import vtrace
from kgm3po.agents.rollout import Rollout, flatten, next_step
from kgm3po.settings import Bounds, unknown

OPTIMIZERS = ("rmsprop", "adam")


@dataclass(frozen=True)
class IMPALAConfig(AgentConfig):
    """IMPALA hyperparameters (sources in the module docstring)."""

    rollout: int = 32
    """Unroll length: steps per env per actor task."""
    actors: int = 2
    """Ray actors; ``TrainConfig.num_envs`` is split evenly over them."""
    learner_batch: int = 0
    """Unrolls (one per actor) batched into one update; 0: all ``actors``."""
    gamma: float = 0.99
    """Discount."""
    rho_bar: float = 1.0
    """V-trace truncation ρ̄ of the importance weights in the TD errors and the policy gradient."""
    c_bar: float = 1.0
    """V-trace truncation c̄ of the trace coefficients."""
    vtrace_lambda: float = 1.0
    """λ of the traces ``c_t = λ min(c̄, π/μ)`` (1: the paper's V-trace)."""
    value_coef: float = 0.5
    """Weight of the value loss ``0.5 (vs - V)^2`` (the paper's baseline cost)."""
    entropy_coef: float = 1e-3
    """Weight of the entropy bonus."""
    optimizer: str = "rmsprop"
    """``rmsprop`` (the paper) or ``adam`` (eps 1e-5)."""
    lr: float = 6e-4
    """Learning rate."""
    anneal_lr: bool = True
    """Anneal the learning rate linearly to 0 over the budget (the paper)."""
    rms_alpha: float = 0.99
    """RMSProp decay of the squared-gradient average."""
    rms_eps: float = 0.01
    """RMSProp ε."""
    max_grad_norm: float = 40.0
    """Global gradient-norm clip (of the summed loss)."""
    hidden: int = 256
    """Width of the policy and value MLPs."""
    task_embedding: int = 16
    """Width of the learned task embedding."""
    log_std_init: float = -0.5
    """Initial log standard deviation of the Gaussian policy."""
    normalize_obs: bool = True
    """Running mean / std normalisation of the proprio vector."""

    bounds: ClassVar[Bounds] = {
        **AgentConfig.bounds,
        "actors": (1, None),
        "learner_batch": (0, None),
        "rho_bar": (0.0, None),
        "c_bar": (0.0, None),
        "vtrace_lambda": (0.0, 1.0),
        "value_coef": (0.0, None),
        "entropy_coef": (0.0, None),
        "lr": (0.0, None),
        "rms_alpha": (0.0, 1.0),
        "rms_eps": (0.0, None),
        "max_grad_norm": (0.0, None),
        "hidden": (1, None),
        "task_embedding": (1, None),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 <= self.learner_batch <= self.actors:
            raise ValueError(
                f"impala setting learner_batch must be in 0..actors={self.actors}, got {self.learner_batch}"
            )
        if self.optimizer not in OPTIMIZERS:
            raise unknown("impala optimizer", self.optimizer, OPTIMIZERS, "")

    @property
    def batch(self) -> int:
        """Unrolls per update."""
        return self.learner_batch or self.actors


class IMPALA:
    """The IMPALA learner (and, in each Ray actor, the behaviour policy)."""

    name = "impala"
    collector = "ray"

    def __init__(self, obs_space: gym.spaces.Dict, action_dim: int, num_tasks: int, cfg: IMPALAConfig) -> None:
        self.cfg = cfg
        self.model = ActorCritic(
            obs_space,
            action_dim,
            num_tasks,
            cfg.hidden,
            task_embedding=cfg.task_embedding,
            log_std_init=cfg.log_std_init,
            normalize_obs=cfg.normalize_obs,
        )
        self._optim: torch.optim.Optimizer | None = None
        self.updates = 0
        """Learner steps so far; the weights' version, stamped on every action an actor takes with them."""
        self.progress = 0.0

    @property
    def optim(self) -> torch.optim.Optimizer:
        """Built on first use: the actors' copies never need one (and building one imports torch._dynamo, ~2 s)."""
        if self._optim is None:
            c, params = self.cfg, self.model.parameters()
            if c.optimizer == "rmsprop":
                self._optim = torch.optim.RMSprop(params, lr=c.lr, alpha=c.rms_alpha, eps=c.rms_eps)
            else:
                self._optim = torch.optim.Adam(params, lr=c.lr, eps=1e-5)
        return self._optim

    @torch.no_grad()
    def act(
        self, obs: dict[str, torch.Tensor], deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> tuple[np.ndarray, dict[str, torch.Tensor]]:
        raw, logp, _ = sample(self.model, obs, deterministic)
        extras = {
            "raw_action": raw,
            "logprob": logp,
            "version": torch.full((raw.shape[0],), self.updates, dtype=torch.long),
        }
        return raw.clamp(-1, 1).numpy().astype(np.float64), extras

    def update(self, ro: Rollout) -> dict[str, float]:
        c = self.cfg
        lr = c.lr * max(1.0 - self.progress, 0.0) if c.anneal_lr else c.lr
        for g in self.optim.param_groups:
            g["lr"] = lr
        T, N = ro.T, ro.N
        obs = flatten(ro.obs)
        mean, log_std, v = self.model(obs)
        raw = ro.extras["raw_action"].reshape(T * N, -1)
        logp = gaussian_log_prob(raw, mean, log_std)
        values = v.reshape(T, N)
        v_next = next_step(ro, values.detach(), lambda o: self.model(o)[2])  # V of final / bootstrap obs fresh
        log_rhos = logp.detach().reshape(T, N) - ro.extras["logprob"]
        vt = vtrace(
            log_rhos,
            ro.rewards,
            values.detach(),
            v_next,
            ro.terminated,
            ro.truncated,
            c.gamma,
            c.rho_bar,
            c.c_bar,
            c.vtrace_lambda,
        )
        pg = -(vt.pg_advantages.reshape(-1) * logp).sum()
        v_loss = 0.5 * ((vt.vs.reshape(-1) - v) ** 2).sum()
        entropy = gaussian_entropy(log_std).sum()
        loss = pg + c.value_coef * v_loss - c.entropy_coef * entropy
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.model.parameters(), c.max_grad_norm)
        self.optim.step()
        self.updates += 1
        if self.model.norm is not None:  # after the step (as PPO): an on-policy batch has ratios of exactly 1
            self.model.norm.update(obs["proprio"])
        B = T * N
        out = {
            "policy_loss": pg.item() / B,
            "value_loss": v_loss.item() / B,
            "entropy": entropy.item() / B,
            "rho_mean": vt.rhos.mean().item(),
            "rho_clip_frac": (vt.rhos > c.rho_bar + 1e-4).float().mean().item(),  # not float noise of ratio 1
            "grad_norm": float(grad_norm),
            "explained_variance": explained_variance(vt.vs.reshape(-1), v.detach()),
            "lr": lr,
        }
        if "version" in ro.extras:
            out["policy_lag"] = float((self.updates - 1 - ro.extras["version"].double()).mean())
        return out

    def policy_state(self) -> dict[str, Any]:
        """What an actor needs to act: the model's weights and buffers (no optimiser), and their version."""
        return {"model": self.model.state_dict(), "version": self.updates}

    def load_policy_state(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.updates = int(state["version"])

    def state_dict(self) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "optim": self.optim.state_dict(),
            "updates": self.updates,
            "config": asdict(self.cfg),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.optim.load_state_dict(state["optim"])
        self.updates = int(state["updates"])
