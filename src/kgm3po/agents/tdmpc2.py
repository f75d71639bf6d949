"""TD-MPC2 (Hansen, Su, Wang, ICLR 2024) on the shared encoders, single- and multi-task.

Model (``TDMPC2Model``): the ``LatentModel`` of ``world_model.py`` — the shared ``ObservationEncoder`` (image
CNN, scene-graph GNN on ``camera+kg``, goal text, proprio) into a SimNorm latent ``z = h(s, e)``, latent
dynamics ``d(z, a, e)`` and a two-hot reward ``R(z, a, e)`` — plus a tanh-squashed Gaussian policy prior
``pi(z, e)`` (log-std squashed into [−10, 2]) and an ensemble of ``num_q`` Q heads ``Q(z, a, e)`` (two-hot,
101 bins in symlog space on [−10, 10], dropout 0.01 after the first layer, last layers of R and Q zero), with
Polyak target copies of the Q heads (τ 0.01). ``e`` is a learned task embedding (max-norm 1), so ``--task
all`` is multi-task TD-MPC2. All layers are Linear → LayerNorm → Mish.

Learning, per gradient step on a batch of ``horizon``-step sub-trajectories from replay (ρ 0.5 per step):
consistency ``‖d(z_t, a_t) − sg(h(s_{t+1}))‖²`` (×20), reward CE (×0.1), and Q CE (×0.1, every head) against
``r + γ (1 − terminated) min(Q̄_i, Q̄_j)(z', a' ~ pi(z'))`` with two random target heads; one Adam step (lr
3e-4, encoder ×0.3, grad-norm clip 20) through the encoder — so on ``camera+kg`` the GNN learns from these
losses. Then the policy step on the detached latents: ``−(α H + Q̄/S)`` with ``Q̄`` the mean of two random
online heads, ``S`` an EMA (0.01) of their 5–95 % range floored at 1, α = 1e-4. Random-shift augmentation
(±4 px) of images, as the official pixel setting.

Acting: MPPI in latent space (``planner.mppi``, the planner M3PO uses too) every step after ``learning_starts``
env steps of uniform-random actions: ``policy_samples`` sequences rolled out from the prior plus Gaussian ones
around the mean, scored by ``Σ γᵗ R̂ₜ + γᴴ Q̄(z_H, pi(z_H))``, elites weighted by ``exp((score − max) /
temperature)`` (the official ``exp(0.5 · (score − max))``), warm-started from each env's previous plan shifted
by one step; the executed action is an elite's first action drawn by weight
plus the plan's std as noise. ``deterministic`` (evaluation) executes the weighted mean's first action.

Departures from the official code, and why:

* The replay is torchrl's ``ReplayBuffer`` on a ``LazyTensorStorage`` with a fragmented ``SliceSampler``
  (interleaved vector-env streams are put back into episodes by episode id and step), compact as SAC's
  (``replay.py``); capacity 100k transitions, not 1M (memory; SAC's docstring gives bytes per transition).
* Update-to-data ratio, batch, model size and MPPI budget are a CPU preset (below); the official values are
  one command line away.
* The discount is a setting (default 0.95: the official heuristic ``clip((T/5 − 1)/(T/5), 0.95, 0.995)`` gives
  0.95 for every task here, whose episodes last 24–48 steps).
* The policy's entropy term is that of the summed log-density, not rescaled by the action dimension.
* Evaluation executes the weighted MPPI mean instead of a drawn elite (the protocol's deterministic policy).
* The replay is not checkpointed (as SAC): after a resume the agent acts with MPPI at once and makes no
  gradient step until the buffer holds ``learning_starts`` transitions again.

Presets: the default is a CPU preset — ``size=cpu`` (latent 64, heads 128, encoder MLP 256, 5 Qs),
``batch_size`` 32, ``utd`` 1/16, MPPI 32 samples × 2 iterations, 4 from the policy, 4 elites — chosen so that
planning and learning add about 10 ms per env step (a 500k-step ``cpu``-budget run: about two hours on 2
cores). The official 5M setting is ``--set size=5m --set batch_size=256 --set utd=1 --set plan.samples=512
--set plan.iterations=6 --set plan.elites=64 --set plan.policy_samples=24``. The measured cost of each per
gradient step and per planned step: BENCHMARKS.md ("Baseline agents: cost"), from
``benchmarks/bench_agent_cost.py``.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from tensordict import TensorDict
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SliceSampler

from kgm3po.agents.base import AgentConfig
from kgm3po.agents.common import TwoHot, mlp, random_shift, squashed_gaussian
from kgm3po.agents.planner import PlannerConfig, mppi
from kgm3po.agents.replay import CompactObs, mean_metrics
from kgm3po.agents.rollout import Rollout, flatten
from kgm3po.agents.world_model import LatentModel, ModelSize
from kgm3po.models import EncoderConfig
from kgm3po.settings import Bounds


@dataclass(frozen=True)
class TDMPC2Size:
    """One model size: the official ones by parameter count (common/__init__.py) and a CPU one."""

    enc_dim: int
    """Hidden width of the latent encoder ``h``."""
    mlp_dim: int
    """Hidden width of dynamics, reward, policy and Q heads."""
    latent: int
    """Latent width (SimNorm groups of 8)."""
    enc_layers: int = 2
    """Layers of the latent encoder, its output layer included (official ``num_enc_layers``)."""
    num_q: int = 5
    """Q heads in the ensemble."""
    task_dim: int = 96
    """Learned task-embedding width."""


SIZES: dict[str, TDMPC2Size] = {
    "tiny": TDMPC2Size(32, 64, 32, num_q=2, task_dim=8),
    "cpu": TDMPC2Size(256, 128, 64, task_dim=16),
    "1m": TDMPC2Size(256, 384, 128, num_q=2),
    "5m": TDMPC2Size(256, 512, 512),
    "19m": TDMPC2Size(1024, 1024, 768, 3),
    "48m": TDMPC2Size(1792, 1792, 768, 4),
    "317m": TDMPC2Size(4096, 4096, 1376, 5, num_q=8),
}
"""``tiny`` for tests, ``cpu`` the default, the rest the official sizes (``5m`` the official default)."""


@dataclass(frozen=True)
class MPPIConfig(PlannerConfig):
    """TD-MPC2's MPPI, sized for a 2-core CPU (official: 512 samples, 24 from the policy, 6 iterations, 64
    elites; the same temperature and std bounds)."""

    horizon: int = 3
    """Planning horizon (steps); also the length of the training sub-trajectories."""
    samples: int = 32
    """Sequences per iteration, the policy ones included."""
    policy_samples: int = 4
    """Sequences rolled out from the policy prior."""
    iterations: int = 2
    """MPPI iterations."""
    elites: int = 4
    """Best sequences refitting the sampling distribution."""
    temperature: float = 2.0
    """Elite weights ``exp((score - best) / temperature)``: TD-MPC2's ``temperature`` 0.5 multiplies the score,
    so the same weights are 1 / 0.5 here."""
    normalise: bool = False
    """Scores are not normalised by their spread (TD-MPC2's fixed temperature)."""
    min_std: float = 0.05
    """Lower bound of the sampling std."""
    max_std: float = 2.0
    """Initial sampling std (the upper bound)."""


@dataclass(frozen=True)
class TDMPC2Config(AgentConfig):
    """TD-MPC2 hyperparameters: the official ones, with the CPU preset of the module docstring."""

    size: str = "cpu"
    """Model size: tiny, cpu, 1m, 5m (official default), 19m, 48m, 317m."""
    rollout: int = 8
    """Steps per env between update rounds."""
    gamma: float = 0.95
    """Discount (the official heuristic's value for 24–48-step episodes)."""
    lr: float = 3e-4
    """Adam learning rate."""
    enc_lr_scale: float = 0.3
    """Learning-rate factor of the observation and latent encoders."""
    grad_clip: float = 20.0
    """Gradient-norm clip of the model step."""
    tau: float = 0.01
    """Polyak rate of the target Q heads."""
    rho: float = 0.5
    """Per-step weight of the multi-step losses."""
    consistency_coef: float = 20.0
    reward_coef: float = 0.1
    value_coef: float = 0.1
    entropy_coef: float = 1e-4
    """α of the policy's entropy bonus."""
    log_std_min: float = -10.0
    log_std_max: float = 2.0
    batch_size: int = 32
    """Sub-trajectories per gradient step (official 256)."""
    utd: float = 1 / 16
    """Gradient steps per env step (official 1)."""
    learning_starts: int = 1000
    """Env steps of uniform-random actions before the first gradient step (official max(1000, 5 episodes));
    after a resume, transitions to refill before gradient steps resume."""
    capacity: int = 100_000
    """Replay capacity in transitions."""
    augment: bool = True
    """Random-shift augmentation of ``rgb`` in the update."""
    shift_pad: int = 4
    mpc: bool = True
    """Act with MPPI (off: the policy prior acts, as TD-MPC2's ``mpc=false``)."""
    plan: MPPIConfig = field(default_factory=MPPIConfig)

    bounds: ClassVar[Bounds] = {
        **AgentConfig.bounds,
        "lr": (0.0, None),
        "enc_lr_scale": (0.0, None),
        "grad_clip": (0.0, None),
        "tau": (1e-6, 1.0),
        "rho": (0.0, 1.0),
        "consistency_coef": (0.0, None),
        "reward_coef": (0.0, None),
        "value_coef": (0.0, None),
        "entropy_coef": (0.0, None),
        "batch_size": (1, None),
        "utd": (0.0, None),
        "learning_starts": (0, None),
        "capacity": (1, None),
        "shift_pad": (0, None),
    }
    choices: ClassVar[dict[str, tuple[Any, ...]]] = {"size": tuple(SIZES)}

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.capacity < self.learning_starts:
            raise ValueError(f"capacity {self.capacity} must be >= learning_starts {self.learning_starts}")


class TDMPC2Model(LatentModel):
    """Encoder, dynamics and reward (``LatentModel``), the policy prior and the Q ensemble with its target."""

    def __init__(
        self, obs_space: gym.spaces.Dict, action_dim: int, num_tasks: int, size: TDMPC2Size, cfg: TDMPC2Config
    ) -> None:
        bins = TwoHot()
        shared = ModelSize(latent=size.latent, hidden=size.mlp_dim, task_dim=size.task_dim)
        enc = EncoderConfig(use_graph="graph" in obs_space.spaces)
        super().__init__(obs_space, action_dim, num_tasks, shared, enc, bins, size.enc_dim, size.enc_layers - 1)
        L, H, E, A = size.latent, size.mlp_dim, size.task_dim, action_dim
        self.pi_net = mlp(L + E, H, 2 * A)
        self.Qs = nn.ModuleList([_q_head(L + A + E, H, bins.bins) for _ in range(size.num_q)])
        self.Qs_target = copy.deepcopy(self.Qs).requires_grad_(False)
        self.log_std_min, self.log_std_max = cfg.log_std_min, cfg.log_std_max

    def pi(self, z: torch.Tensor, e: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """(action in [−1, 1], its log-probability) from the squashed Gaussian prior."""
        mean, raw = self.pi_net(torch.cat([z, e], -1)).chunk(2, -1)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(raw) + 1)
        return squashed_gaussian(mean, log_std, deterministic)

    def prior(self, z: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        """A sample of the policy prior (the planner's prior)."""
        return self.pi(z, e)[0]

    def terminal(self, z: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        """``Q̄(z, π(z))``, the average of two heads (what the planner adds after its horizon)."""
        return self.q(z, self.pi(z, e)[0], e, "avg")

    def q_logits(self, z: torch.Tensor, a: torch.Tensor, e: torch.Tensor, target: bool = False) -> torch.Tensor:
        """(num_q, …, bins) logits of every head."""
        za = torch.cat([z, a, e], -1)
        return torch.stack([q(za) for q in (self.Qs_target if target else self.Qs)])

    def q(self, z: torch.Tensor, a: torch.Tensor, e: torch.Tensor, how: str, target: bool = False) -> torch.Tensor:
        """The ``min`` or ``avg`` of two randomly chosen heads' values."""
        heads = self.Qs_target if target else self.Qs
        i, j = torch.randperm(len(heads))[:2].tolist()
        za = torch.cat([z, a, e], -1)
        qi, qj = self.bins.value(heads[i](za)), self.bins.value(heads[j](za))
        return torch.min(qi, qj) if how == "min" else (qi + qj) / 2

    @torch.no_grad()
    def update_target(self, tau: float) -> None:
        for p, tp in zip(self.Qs.parameters(), self.Qs_target.parameters(), strict=True):
            tp.lerp_(p, tau)

    def encoder_parameters(self) -> list[nn.Parameter]:
        return [*self.obs_encoder.parameters(), *self.h.parameters()]


def _q_head(inp: int, hidden: int, bins: int) -> nn.Sequential:
    """A two-hot Q head: ``mlp`` with dropout 0.01 after its first Linear, last layer zero."""
    net = mlp(inp, hidden, bins)
    net.insert(1, nn.Dropout(0.01))
    nn.init.zeros_(net[-1].weight)
    nn.init.zeros_(net[-1].bias)
    return net


class PercentileScale:
    """EMA of the 5–95 % range of a batch of values, floored at 1 (TD-MPC2's policy-loss scale)."""

    def __init__(self, tau: float = 0.01) -> None:
        self.tau, self.value = tau, 1.0

    def update(self, x: torch.Tensor) -> float:
        lo, hi = torch.quantile(x.detach().reshape(-1).float(), torch.tensor([0.05, 0.95])).tolist()
        self.value += self.tau * (max(hi - lo, 1.0) - self.value)
        return self.value


class TDMPC2:
    """TD-MPC2 for a batch of envs: plans every action, stores every rollout, ``utd`` gradient steps per env step."""

    name = "tdmpc2"
    collector = "vector"

    def __init__(self, obs_space: gym.spaces.Dict, action_dim: int, num_tasks: int, cfg: TDMPC2Config) -> None:
        self.cfg = cfg
        self.action_dim = action_dim
        self.model = TDMPC2Model(obs_space, action_dim, num_tasks, SIZES[cfg.size], cfg)
        self.view = self.model.obs_encoder.view
        self.compact = CompactObs(obs_space, self.view)
        own = {id(p) for p in (*self.model.encoder_parameters(), *self.model.pi_net.parameters())}
        self.optim = torch.optim.Adam(
            [
                {"params": self.model.encoder_parameters(), "lr": cfg.lr * cfg.enc_lr_scale},
                {"params": [p for p in self.model.parameters() if p.requires_grad and id(p) not in own]},
            ],
            lr=cfg.lr,
        )
        self.pi_optim = torch.optim.Adam(self.model.pi_net.parameters(), lr=cfg.lr, eps=1e-5)
        self.scale = PercentileScale()
        self.buffer = self._new_buffer()
        self.env_steps = 0
        """Transitions received by ``update`` (checkpointed; ends the warm-up)."""
        self.grad_steps = 0
        self.utd_debt = 0.0
        self.episodes = 0
        """Episode ids handed out to the replay's trajectories."""
        self._episode: torch.Tensor | None = None
        self._step: torch.Tensor | None = None
        self._plans: dict[int, torch.Tensor] = {}
        """Previous MPPI means per batch size (training envs, evaluation env), for the warm start."""
        self.plan_s = 0.0
        self.progress = 0.0

    def _new_buffer(self) -> ReplayBuffer:
        sampler = SliceSampler(
            slice_len=self.cfg.plan.horizon, traj_key="episode", step_key="step", fragmented=True, strict_length=True
        )
        return ReplayBuffer(
            storage=LazyTensorStorage(self.cfg.capacity),
            sampler=sampler,
            batch_size=self.cfg.batch_size * self.cfg.plan.horizon,
        )

    @property
    def warming_up(self) -> bool:
        return self.env_steps < self.cfg.learning_starts

    # ---------------------------------------------------------------- acting
    @torch.no_grad()
    def act(
        self, obs: dict[str, torch.Tensor], deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> tuple[np.ndarray, dict[str, torch.Tensor]]:
        """Uniform-random actions (from ``rng``) during the warm-up, else MPPI (or the prior with ``mpc`` off);
        ``deterministic`` (evaluation) plans without noise. No extras: the replay holds what the update needs."""
        n = len(obs["proprio"])
        if self.warming_up and not deterministic:
            rng = np.random.default_rng() if rng is None else rng
            return rng.uniform(-1.0, 1.0, (n, self.action_dim)), {}
        self.model.eval()
        z, e = self.model.encode(obs)
        if self.cfg.mpc:
            t0 = time.perf_counter()
            prev = self._plans.get(n)
            action, self._plans[n] = mppi(self.model, z, e, self.cfg.plan, self.cfg.gamma, prev, not deterministic)
            self.plan_s += time.perf_counter() - t0
        else:
            action = self.model.pi(z, e, deterministic)[0]
        self.model.train()
        return action.numpy().astype(np.float64), {}

    def episodes_ended(self, done: np.ndarray) -> None:
        """Forget the warm-start plans of the envs whose episode ended (``done``: one flag per env)."""
        plans = self._plans.get(len(done))
        if plans is not None:
            plans[torch.as_tensor(np.asarray(done, bool))] = 0.0

    # ---------------------------------------------------------------- replay
    def store(self, ro: Rollout) -> None:
        """Add the rollout's transitions, env-major, each tagged with its episode id and step (the sampler cuts
        sub-trajectories within episodes from them)."""
        T, N = ro.T, ro.N
        if self._episode is None or len(self._episode) != N:
            self._episode = self.episodes + torch.arange(N)
            self._step = torch.zeros(N, dtype=torch.long)
            self.episodes += N
        episode, step = torch.empty(T, N, dtype=torch.long), torch.empty(T, N, dtype=torch.long)
        done = (ro.terminated + ro.truncated) > 0
        for t in range(T):
            episode[t], step[t] = self._episode, self._step
            self._step = self._step + 1
            ended = done[t]
            if ended.any():
                k = int(ended.sum())
                self._episode = self._episode.clone()
                self._episode[ended] = self.episodes + torch.arange(k)
                self._step[ended] = 0
                self.episodes += k
        order = lambda x: x.transpose(0, 1).reshape(T * N, *x.shape[2:])  # noqa: E731  env-major
        td = TensorDict(
            {
                "obs": self.compact.pack(flatten(_env_major(ro.obs))),
                "next_obs": self.compact.pack(flatten(_env_major(ro.next_obs))),
                "action": order(ro.actions),
                "reward": order(ro.rewards),
                "terminated": order(ro.terminated) > 0,
                "episode": order(episode),
                "step": order(step),
            },
            batch_size=[T * N],
        )
        self.buffer.extend(td)

    def sample(self) -> tuple[dict, dict, torch.Tensor, torch.Tensor, torch.Tensor]:
        """A batch of sub-trajectories: obs at their start (B, …), next obs (H, B, …), actions (H, B, A),
        rewards and terminated flags (H, B)."""
        H = self.cfg.plan.horizon
        batch = self.buffer.sample().reshape(-1, H)  # (B, H)
        first = self.compact.unpack(batch["obs"][:, 0])
        nxt = self.compact.unpack(batch["next_obs"].transpose(0, 1).reshape(-1))
        if self.cfg.augment and self.view == "rgb":
            first["rgb"] = random_shift(first["rgb"], self.cfg.shift_pad)
            nxt["rgb"] = random_shift(nxt["rgb"], self.cfg.shift_pad)
        t = lambda x: x.transpose(0, 1)  # noqa: E731
        return first, nxt, t(batch["action"]), t(batch["reward"]).float(), t(batch["terminated"]).float()

    # ---------------------------------------------------------------- learning
    def update(self, ro: Rollout) -> dict[str, float]:
        """Store the rollout, then ``round(utd × T × N)`` gradient steps (none while the buffer holds fewer than
        ``learning_starts`` transitions)."""
        c = self.cfg
        n = ro.T * ro.N
        self.store(ro)
        self.env_steps += n
        steps = 0
        if len(self.buffer) >= max(c.learning_starts, c.plan.horizon):
            self.utd_debt += c.utd * n
            steps = math.floor(self.utd_debt + 0.5)
            self.utd_debt -= steps
        out = mean_metrics(self.gradient_step, steps)
        out.update(buffer_size=float(len(self.buffer)), grad_steps=float(self.grad_steps), pi_scale=self.scale.value)
        return out

    def gradient_step(self) -> dict[str, float]:
        """The model step (consistency, reward, Q losses through the encoder), the policy step on the detached
        latents, and the target update."""
        c, m = self.cfg, self.model
        H = c.plan.horizon
        obs, next_obs, action, reward, terminated = self.sample()
        B = action.shape[1]
        with torch.no_grad():
            next_z, next_e = m.encode(next_obs)  # (H*B, L): time-major
            next_a = m.pi(next_z, next_e)[0]
            td = reward.reshape(-1) + c.gamma * (1 - terminated.reshape(-1)) * m.q(
                next_z, next_a, next_e, "min", target=True
            )
            next_z, td = next_z.view(H, B, -1), td.view(H, B)
        z, e = m.encode(obs)
        zs = [z]
        consistency = torch.zeros(())
        for t in range(H):
            z = m.next(z, action[t], e)
            consistency = consistency + c.rho**t * F.mse_loss(z, next_z[t])
            zs.append(z)
        lat = torch.stack(zs[:-1])  # (H, B, L)
        ee = e.expand(H, *e.shape)
        weights = c.rho ** torch.arange(H, dtype=torch.float32)
        reward_loss = (m.bins.loss(m.reward_logits(lat, action, ee), reward).mean(1) * weights).sum()
        q_logits = m.q_logits(lat, action, ee)  # (Q, H, B, bins)
        value_loss = (m.bins.loss(q_logits, td.expand(len(q_logits), H, B)).mean((0, 2)) * weights).sum()
        loss = (c.consistency_coef * consistency + c.reward_coef * reward_loss + c.value_coef * value_loss) / H
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(m.parameters(), c.grad_clip)
        self.optim.step()
        pi_stats = self.policy_step(torch.stack(zs).detach(), e.detach())
        m.update_target(c.tau)
        self.grad_steps += 1
        return {
            "consistency_loss": consistency.item() / H,
            "reward_loss": reward_loss.item() / H,
            "value_loss": value_loss.item() / H,
            "total_loss": loss.item(),
            "grad_norm": float(grad_norm),
            "td_target_mean": td.mean().item(),
            **pi_stats,
        }

    def policy_step(self, zs: torch.Tensor, e: torch.Tensor) -> dict[str, float]:
        """``mean_t ρᵗ (α log π − Q̄ / S)`` over the H + 1 latents of the batch; only the policy moves."""
        c, m = self.cfg, self.model
        ee = e.expand(len(zs), *e.shape)
        action, logp = m.pi(zs, ee)
        m.Qs.requires_grad_(False)
        try:
            q = m.q(zs, action, ee, "avg")
        finally:
            m.Qs.requires_grad_(True)
        scale = self.scale.update(q[0])
        weights = c.rho ** torch.arange(len(zs), dtype=torch.float32)
        loss = ((c.entropy_coef * logp - q / scale).mean(1) * weights).mean()
        self.pi_optim.zero_grad(set_to_none=True)
        loss.backward()
        self.pi_optim.step()
        return {"pi_loss": loss.item(), "entropy": -logp.mean().item(), "q_mean": q.mean().item()}

    # ---------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Model (target heads included), optimisers, the policy scale and counters; not the replay buffer."""
        return {
            "model": self.model.state_dict(),
            "optim": self.optim.state_dict(),
            "pi_optim": self.pi_optim.state_dict(),
            "scale": self.scale.value,
            "env_steps": self.env_steps,
            "grad_steps": self.grad_steps,
            "utd_debt": self.utd_debt,
            "config": asdict(self.cfg),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.optim.load_state_dict(state["optim"])
        self.pi_optim.load_state_dict(state["pi_optim"])
        self.scale.value = float(state["scale"])
        self.env_steps = int(state["env_steps"])
        self.grad_steps = int(state["grad_steps"])
        self.utd_debt = float(state["utd_debt"])


def _env_major(obs: Any) -> Any:
    """(T, N, …) → (N, T, …) through nested dicts, so ``flatten`` lays out each env's steps contiguously."""
    if isinstance(obs, dict):
        return {k: _env_major(v) for k, v in obs.items()}
    return obs.transpose(0, 1)
