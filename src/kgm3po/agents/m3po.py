"""M3PO and KG-M3PO (docs/architecture.md §7).

From the M3PO paper (Narendra, Makarov, Panov, 2025; public description only, no official code): an implicit
world model (no observation reconstruction), hybrid exploration combining model-based planning with a
model-free uncertainty bonus equal to the gap between model-based and model-free value estimates, a
trust-region (PPO) policy update, and multi-task learning through task embeddings.

Defined by this project (the paper gives no code): the world model of ``world_model.py`` (TD-MPC2-style
SimNorm latent, two-hot symlog reward / value heads) on the fused state; collection with an MPPI plan
(``planner.py``, policy prior) with probability ``p_plan`` annealed to 0, otherwise a policy sample; the stored
log-probability is that of the executed action under the current policy, planner actions included (for a policy
sample, of the sample before it is clamped to the action bounds, as in PPO; the env, the world model and the bonus
see the clamped action); the bonus
``b = |Q_MB - Q_MF|`` with ``Q_MF = r + gamma (1 - d) V(h(s'))`` and ``Q_MB = R(z, a) + gamma (1 - d) V(d(z, a))``,
divided by a running scale, clipped to [0, b_max] and added with weight beta (annealed to 0) to the reward of
the policy's advantages only; losses = PPO clipped surrogate on GAE advantages (dual-clipped: with planner
actions in the rollout the ratio of a negative-advantage sample is bounded by ``dual_clip``, so "the clipped
ratio bounds the update" of docs/architecture.md §7 holds for off-policy actions too) + value (two-hot CE against
GAE returns) - entropy + world-model losses (multi-step latent consistency with rho-discount, reward CE), all
back-propagated into the shared encoder — and so, for KG-M3PO (``obs="camera+kg"``), into the scene-graph GNN.
Minibatches are whole env sequences, so the multi-step losses see consecutive steps.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from kgm3po.agents.base import CLIPPED_PG_BOUNDS, AgentConfig, ModelPolicyState
from kgm3po.agents.common import RunningScale, TwoHot, gaussian_entropy, gaussian_log_prob, linear_schedule
from kgm3po.agents.planner import PlannerConfig, mppi
from kgm3po.agents.returns import behaviour_weights, clipped_surrogate, gae
from kgm3po.agents.rollout import Rollout, flatten, index, next_step
from kgm3po.agents.world_model import MODEL_SIZES, WorldModel, model_size
from kgm3po.models import EncoderConfig
from kgm3po.settings import Bounds


@dataclass(frozen=True)
class M3POConfig(AgentConfig):
    """Hyperparameters: the PPO part as this project's PPO baseline (γ 0.8, λ 0.9, 4 epochs × 8 minibatches,
    for 24-48-step episodes on 2 cores), the world-model weights from TD-MPC2. Why γ 0.8 and not the
    reference's 0.99: docs/architecture.md §7; the runs behind it: BENCHMARKS.md."""

    size: str = "cpu"
    """World-model size preset (``world_model.MODEL_SIZES``): tiny, cpu, medium, base."""
    rollout: int = 64
    """Steps per env per update (T)."""
    gamma: float = 0.8
    """Discount of the returns, the advantages, the bonus and the planner's scores."""
    gae_lambda: float = 0.9
    clip: float = 0.2
    """PPO ratio clip."""
    dual_clip: float = 3.0
    """Lower bound ``dual_clip * A`` of the surrogate where the advantage is negative (dual-clip PPO, Ye et al.
    2020; 0 switches it off): planner actions lie in the policy's tails, where the plain clip leaves
    ``ratio * A`` unbounded for ``A < 0`` (BENCHMARKS.md)."""
    epochs: int = 4
    """Passes over each rollout (fewer halve the update time but learned less per env step: BENCHMARKS.md)."""
    minibatches: int = 8
    """Minibatches per pass (split by env, so each holds whole sequences)."""
    lr: float = 3e-4
    """Initial learning rate."""
    desired_kl: float = 0.0
    """Adaptive learning rate (rsl_rl's schedule) when > 0: after each minibatch the rate is divided by 1.5
    when the KL between the old and new policy exceeds 2x this, multiplied by 1.5 when it falls below half.
    Off by default: with an encoder shared by policy, value and world model it slows learning (BENCHMARKS.md)."""
    decoupled: bool = True
    """With ``--overlap`` (rollouts acted by weights one update old): recompute the rollout's log-probabilities,
    values and latents under the learner's weights, centre the clip there and weight each sample by its
    probability over the acting weights' (decoupled PPO, Hilton et al. 2021). Off, the stored ones are used
    and the policy moves far less per update (BENCHMARKS.md, "Overlapped collection")."""
    max_grad_norm: float = 0.5
    value_coef: float = 0.5
    entropy_coef: float = 1e-3
    log_std_init: float = -0.5
    gripper_std_min: float = 0.0
    """A floor on the policy's standard deviation for the gripper command (0: none, the learned value alone).
    The learned one shrinks where every opening before the target costs the grasp, so that the release is
    never drawn (BENCHMARKS.md, "Why the release is not explored")."""
    policy_std: str = "global"
    """``global``: one learned log standard deviation per action entry, the same in every state (CleanRL's
    PPO); ``state``: that value plus a head on the latent (TD-MPC2's policy prior has one), so that the policy
    can explore the gripper where letting go pays and keep it still where an opening drops what it carries."""
    mean_reg: float = 0.0
    """Weight of a penalty on the squared policy mean before its tanh, per action entry (0: none; the original
    SAC code's ``policy_mean_reg_weight`` is 1e-3 over the mean of the entries). Where the tanh saturates its
    slope vanishes, so an entry held at one bound for a whole stage (the gripper closed through a carry) can no
    longer be moved by the advantage of the next stage (BENCHMARKS.md, "Lever 13")."""
    demo_episodes: int = 0
    """Scripted-expert episodes the trainer plays from the task's own resets before training (their
    successful ones' observations and actions) for ``demo_coef``; 0: none."""
    demo_coef: float = 0.0
    """Weight of a behaviour-cloning term on those transitions, the squared distance between the policy mean
    and the expert's action summed over action entries (0: off), annealed linearly to ``demo_coef_end`` over
    ``demo_fraction`` of the budget. Demonstrations beside the policy gradient (DAPG, Rajeswaran et al. 2018)
    teach a stage the policy's own samples reach too rarely, such as pick-place's release (BENCHMARKS.md,
    "Lever 14")."""
    demo_fraction: float = 1.0
    """Share of the budget over which ``demo_coef`` anneals to ``demo_coef_end``."""
    demo_coef_end: float = 0.0
    """The demonstration term's weight from the end of ``demo_fraction`` on (0: it vanishes; ``demo_coef``: held
    all run). On shell-pick the policy learned the stages after the cover while the term was strong and lost
    them as it faded (BENCHMARKS.md, "Lever 14")."""
    demo_batch: int = 64
    """Expert transitions per minibatch of the update; with ``memory=gru``, whole expert episodes of about as
    many transitions in all (at least one), run through the memory from its zero start."""
    planner: bool = True
    """Ablation switch: MPPI planning during collection."""
    p_plan_start: float = 0.5
    """Probability of executing the planner's action at the start ..."""
    p_plan_end: float = 0.0
    """... annealed linearly to this ..."""
    p_plan_fraction: float = 0.1
    """... over this fraction of the budget: learning starts once the policy, not the planner, acts
    (BENCHMARKS.md)."""
    plan: PlannerConfig = field(default_factory=PlannerConfig)
    bonus: bool = True
    """Ablation switch: the |Q_MB - Q_MF| exploration bonus."""
    beta_start: float = 0.01
    """Weight of the normalised bonus (in [0, bonus_max]) at the start; kept below the shaping reward's scale,
    since the bonus is largest far from the data (BENCHMARKS.md)."""
    beta_end: float = 0.0
    beta_fraction: float = 0.1
    bonus_max: float = 2.0
    world_model_loss: bool = True
    """Ablation switch: consistency and reward losses."""
    memory: str = "none"
    """``gru``: a GRU over the fused state carries a memory through each episode (zero at its start), which the
    latent encoder reads beside the state; PPO then learns on whole rollout sequences through time. ``none``:
    memoryless (the default)."""
    memory_dim: int = 64
    """Width of that memory."""
    freeze_gnn: bool = False
    """Ablation switch (graph observations only): the scene-graph GNN ``h_φ`` gets no gradient and stays at its
    initialisation; the projection ``W_K`` of its readout still learns."""
    model_horizon: int = 3
    """Steps of the multi-step consistency / reward loss."""
    rho: float = 0.5
    """Per-step discount of the multi-step losses."""
    consistency_coef: float = 20.0
    reward_coef: float = 0.1

    bounds: ClassVar[Bounds] = {
        **CLIPPED_PG_BOUNDS,
        "dual_clip": (0.0, None),
        "desired_kl": (0.0, None),
        "p_plan_start": (0.0, 1.0),
        "p_plan_end": (0.0, 1.0),
        "p_plan_fraction": (0.0, 1.0),
        "beta_start": (0.0, None),
        "beta_end": (0.0, None),
        "beta_fraction": (0.0, 1.0),
        "bonus_max": (0.0, None),
        "model_horizon": (1, None),
        "rho": (0.0, 1.0),
        "consistency_coef": (0.0, None),
        "reward_coef": (0.0, None),
        "memory_dim": (1, None),
        "gripper_std_min": (0.0, None),
        "mean_reg": (0.0, None),
        "demo_episodes": (0, None),
        "demo_coef": (0.0, None),
        "demo_fraction": (0.0, 1.0),
        "demo_coef_end": (0.0, None),
        "demo_batch": (1, None),
    }
    choices: ClassVar[dict[str, tuple[Any, ...]]] = {
        "size": tuple(MODEL_SIZES),
        "memory": ("none", "gru"),
        "policy_std": ("global", "state"),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if (self.demo_coef > 0) != (self.demo_episodes > 0):
            raise ValueError(
                f"demo_coef ({self.demo_coef}) and demo_episodes ({self.demo_episodes}) go together: "
                "both > 0, or both 0"
            )


class M3PO(ModelPolicyState):
    """The agent: acts for a batch of envs, learns from full rollouts."""

    name = "m3po"
    collector = "vector"

    def __init__(self, obs_space: gym.spaces.Dict, action_dim: int, num_tasks: int, cfg: M3POConfig) -> None:
        self.cfg = cfg
        self.plan_s = 0.0
        """Seconds spent planning while acting (the trainer reports it as a share of the run's time)."""
        use_graph = "graph" in obs_space.spaces
        self.bins = TwoHot()
        self.model = WorldModel(
            obs_space,
            action_dim,
            num_tasks,
            model_size(cfg.size),
            EncoderConfig(use_graph=use_graph),
            self.bins,
            cfg.log_std_init,
            memory=cfg.memory_dim if cfg.memory == "gru" else 0,
            gripper_std_min=cfg.gripper_std_min,
            state_std=cfg.policy_std == "state",
        )
        self._memory: dict[int, torch.Tensor] = {}
        """Per batch size (the training envs, an evaluation's single env), the memory each env's next step
        starts from."""
        if cfg.freeze_gnn:
            if not use_graph:
                raise ValueError("freeze_gnn needs a graph observation (obs camera+kg); this agent sees none")
            self.model.obs_encoder.freeze_graph()
        self.optim = torch.optim.Adam([p for p in self.model.parameters() if p.requires_grad], lr=cfg.lr)
        self.bonus_scale = RunningScale()
        self.action_dim = action_dim
        self.progress = 0.0
        self.demos: tuple[dict[str, Any], torch.Tensor] | None = None
        """The expert's (observations, actions) for ``demo_coef`` (``set_demos``); not checkpointed: the trainer
        plays the same episodes again on a resume."""
        self.demo_starts: torch.Tensor | None = None
        """Where each expert episode starts among those transitions (memory: they are replayed as sequences)."""

    def set_demos(self, obs: dict[str, Any], actions: torch.Tensor, lengths: torch.Tensor | None = None) -> None:
        """Hand over the scripted expert's transitions (observations batched, actions (D, A) in [-1, 1]), one
        episode after another with ``lengths`` (E,) summing to D; an agent with memory needs the lengths."""
        if len(actions) == 0:
            raise ValueError("set_demos got no expert transitions: no demonstration episode succeeded")
        if lengths is None and self.model.memory is not None:
            raise ValueError("set_demos needs the episode lengths with memory=gru: it replays whole episodes")
        if lengths is not None and int(lengths.sum()) != len(actions):
            raise ValueError(f"set_demos: episode lengths sum to {int(lengths.sum())}, not {len(actions)}")
        self.demos = (obs, actions.float())
        if lengths is not None:
            self.demo_starts = torch.cat([torch.zeros(1, dtype=torch.long), lengths.long().cumsum(0)])

    # ---------------------------------------------------------------- schedules
    @property
    def p_plan(self) -> float:
        c = self.cfg
        return linear_schedule(c.p_plan_start, c.p_plan_end, c.p_plan_fraction, self.progress) if c.planner else 0.0

    @property
    def beta(self) -> float:
        c = self.cfg
        return linear_schedule(c.beta_start, c.beta_end, c.beta_fraction, self.progress) if c.bonus else 0.0

    @property
    def demo_weight(self) -> float:
        c = self.cfg
        return linear_schedule(c.demo_coef, c.demo_coef_end, c.demo_fraction, self.progress) if c.demo_coef > 0 else 0.0

    # ---------------------------------------------------------------- acting
    @torch.no_grad()
    def act(
        self, obs: dict[str, torch.Tensor], deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> tuple[np.ndarray, dict[str, torch.Tensor]]:
        """(actions (N, A) in [-1, 1], extras for the rollout: log-probability under the policy, value, latent;
        with memory, the memory before and after the step)."""
        memory: dict[str, torch.Tensor] = {}
        if self.model.memory is None:
            z, e = self.model.encode(obs)
        else:
            n = len(obs["task_id"])
            m_in = self._memory.get(n)
            if m_in is None:
                m_in = torch.zeros(n, self.cfg.memory_dim)
            z, e, m_out = self.model.encode_step(obs, m_in)
            self._memory[n] = m_out.clone()
            memory = {"memory_in": m_in, "memory_out": m_out}
        mean, log_std = self.model.policy(z, e)
        use = torch.zeros(len(z), dtype=torch.bool)
        if deterministic:
            raw = mean
        else:
            raw = mean + log_std.exp() * torch.randn_like(mean)
            if self.p_plan > 0:
                rng = rng or np.random.default_rng()
                use = torch.as_tensor(rng.random(len(z)) < self.p_plan)
                if use.any():
                    t0 = time.perf_counter()
                    raw[use] = mppi(self.model, z[use], e[use], self.cfg.plan, self.cfg.gamma)[0]
                    self.plan_s += time.perf_counter() - t0
        # the ratio uses the unclamped sample (as PPO does): the Gaussian density at a clamped action is not the
        # probability of executing it, so its gradient is not the policy gradient of the executed policy
        logp = gaussian_log_prob(raw, mean, log_std)
        extras = {"raw_action": raw, "logprob": logp, "value": self.model.value(z, e), "latent": z, "planned": use}
        extras.update(memory)
        return raw.clamp(-1, 1).numpy().astype(np.float64), extras

    # ---------------------------------------------------------------- learning
    def update(self, ro: Rollout) -> dict[str, float]:
        c = self.cfg
        T, N = ro.T, ro.N
        envs_per_mb = max(N // c.minibatches, 1)
        acted = {k: ro.extras[k] for k in ("logprob", "latent", "value", "memory_out") if k in ro.extras}
        weight = None
        if c.decoupled and ro.stale:  # everything the update starts from, under the learner's weights now
            acted = self._proximal(ro, envs_per_mb)
            weight = behaviour_weights(acted["logprob"], ro.extras["logprob"])
        with torch.no_grad():
            z, zn = self._latents(ro, acted["latent"], acted.get("memory_out"))
            e = self.model.task(flatten(ro.obs))
            a = ro.actions.reshape(T * N, -1)
            v_next = self.model.value(zn, e).view(T, N)
            alive = 1.0 - ro.terminated
            q_mf = ro.rewards + c.gamma * alive * v_next
            q_mb = self.model.reward(z, a, e).view(T, N) + c.gamma * alive * self.model.value(
                self.model.next(z, a, e), e
            ).view(T, N)
            gap = (q_mb - q_mf).abs()
            scale = self.bonus_scale.update(gap)
            bonus = (gap / max(scale, 1e-6)).clamp(0.0, c.bonus_max)
            values = acted["value"]
            adv = gae(
                ro.rewards + self.beta * bonus, values, v_next, ro.terminated, ro.truncated, c.gamma, c.gae_lambda
            )
            returns = gae(ro.rewards, values, v_next, ro.terminated, ro.truncated, c.gamma, c.gae_lambda) + values
        stats: dict[str, list[float]] = {}
        for _ in range(c.epochs):
            perm = torch.randperm(N)
            for start in range(0, N, envs_per_mb):
                idx = perm[start : start + envs_per_mb]
                loss, parts = self._loss(ro, idx, adv[:, idx], returns[:, idx], acted["logprob"], weight)
                self.optim.zero_grad(set_to_none=True)
                loss.backward()
                parts["grad_norm"] = float(nn.utils.clip_grad_norm_(self.model.parameters(), c.max_grad_norm))
                self.optim.step()
                self._adapt_lr(parts["approx_kl"])
                parts["lr"] = self.optim.param_groups[0]["lr"]
                for k, v in parts.items():
                    stats.setdefault(k, []).append(v)
        out = {k: float(np.mean(v)) for k, v in stats.items()}
        out.update(bonus=float(bonus.mean()), beta=self.beta, p_plan=self.p_plan, value_gap=float(gap.mean()))
        return out

    def _latents(
        self, ro: Rollout, z: torch.Tensor, memory: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(T*N, L) latents ``z`` of the observations (stored at act time, or recomputed for a stale rollout) and
        of the true next observations: the next step's latent within an episode, freshly encoded at episode ends
        and for the rollout's last step (with memory: from the memory after the step, ``memory`` (T, N, M))."""
        if memory is None:
            zn = next_step(ro, z, lambda o: self.model.encode(o)[0])
        else:
            zn = next_step(ro, z, lambda o, m: self.model.encode_step(o, m)[0], memory)
        return z.reshape(ro.T * ro.N, -1), zn.reshape(ro.T * ro.N, -1)

    def _sequence(self, ro: Rollout, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(z, e, memory), each (T, n, ·), of the rollout's sequences of envs ``idx``, the memory run from the
        one stored at the rollout's first step and zeroed where an episode starts."""
        done = (ro.terminated[:, idx] + ro.truncated[:, idx]).clamp(max=1.0)
        starts = torch.cat([torch.zeros(1, len(idx)), done[:-1]])
        obs = index(ro.obs, (slice(None), idx))
        return self.model.encode_sequence(obs, ro.extras["memory_in"][0, idx], starts)

    def episodes_ended(self, done: np.ndarray) -> None:
        """Zero the memory of the envs whose episode ended (``done``: one flag per env); memoryless: nothing."""
        memory = self._memory.get(len(done))
        if memory is not None:
            memory[torch.as_tensor(np.asarray(done, bool))] = 0.0

    @torch.no_grad()
    def _proximal(self, ro: Rollout, envs_per_chunk: int) -> dict[str, torch.Tensor]:
        """The act-time extras recomputed under the current weights: log-probabilities of the rollout's actions
        (T, N), latents (T, N, L) and values (T, N). With them a stale rollout's advantages and clip are those
        of the learner's policy and value, as when collection and updates take turns."""
        T, N = ro.T, ro.N
        out = {"logprob": torch.empty(T, N), "value": torch.empty(T, N)}
        latents, memories = [], []
        for start in range(0, N, envs_per_chunk):
            idx = torch.arange(start, min(start + envs_per_chunk, N))
            if self.model.memory is None:
                z, e = self.model.encode(flatten(index(ro.obs, (slice(None), idx))))
            else:
                z, e, m = self._sequence(ro, idx)
                z, e = z.reshape(T * len(idx), -1), e.reshape(T * len(idx), -1)
                memories.append(m)
            mean, log_std = self.model.policy(z, e)
            raw = ro.extras["raw_action"][:, idx].reshape(T * len(idx), -1)
            out["logprob"][:, idx] = gaussian_log_prob(raw, mean, log_std).view(T, len(idx))
            out["value"][:, idx] = self.model.value(z, e).view(T, len(idx))
            latents.append(z.view(T, len(idx), -1))
        out["latent"] = torch.cat(latents, 1)
        if memories:
            out["memory_out"] = torch.cat(memories, 1)
        return out

    def _demo_loss(self) -> torch.Tensor:
        """Squared distance of the policy mean to the expert's action, summed over action entries, averaged
        over a random draw of ``demo_batch`` expert transitions; with memory, over whole expert episodes
        (padded to the longest, the padding masked out) run through the memory from zero."""
        c = self.cfg
        demo_obs, demo_actions = self.demos  # type: ignore[misc]
        if self.model.memory is None:
            pick = torch.randint(len(demo_actions), (c.demo_batch,))
            zd, ed = self.model.encode(index(demo_obs, pick))
            return (self.model.policy(zd, ed)[0] - demo_actions[pick]).pow(2).sum(-1).mean()
        starts = self.demo_starts  # type: ignore[assignment]
        lengths = starts[1:] - starts[:-1]
        k = max(1, round(c.demo_batch / lengths.float().mean().item()))
        episodes = torch.randint(len(lengths), (k,))
        T = int(lengths[episodes].max())
        step = torch.arange(T)[:, None]
        valid = step < lengths[episodes][None, :]  # (T, k)
        ids = starts[episodes][None, :] + torch.minimum(step, lengths[episodes][None, :] - 1)
        first = torch.zeros(T, k)
        first[0] = 1.0
        zd, ed, _ = self.model.encode_sequence(index(demo_obs, ids), torch.zeros(k, c.memory_dim), first)
        err = (self.model.policy(zd, ed)[0] - demo_actions[ids]).pow(2).sum(-1)
        return err[valid].mean()

    def _loss(
        self,
        ro: Rollout,
        idx: torch.Tensor,
        adv: torch.Tensor,
        returns: torch.Tensor,
        old_logp: torch.Tensor,
        weight: torch.Tensor | None,
    ) -> tuple[torch.Tensor, dict[str, float]]:
        c = self.cfg
        T, n = ro.T, len(idx)
        if self.model.memory is None:
            z, e = self.model.encode(flatten(index(ro.obs, (slice(None), idx))))
        else:  # back-propagation through the whole sequence
            z, e, _ = self._sequence(ro, idx)
            z, e = z.reshape(T * n, -1), e.reshape(T * n, -1)
        mean, log_std = self.model.policy(z, e)
        raw = ro.extras["raw_action"][:, idx].reshape(T * n, -1)
        logp = gaussian_log_prob(raw, mean, log_std)
        # clamped before exp so a planner action's ratio stays finite (beyond the dual clip it has no gradient)
        ratio = (logp - old_logp[:, idx].reshape(-1)).clamp(max=20.0).exp()
        a = adv.reshape(-1)
        a = (a - a.mean()) / (a.std() + 1e-8)
        surrogate = clipped_surrogate(ratio, a, c.clip, c.dual_clip)
        if weight is not None:
            surrogate = surrogate * weight[:, idx].reshape(-1)
        pg = -surrogate.mean()
        v_loss = self.bins.loss(self.model.value_logits(z, e), returns.reshape(-1)).mean()
        entropy = gaussian_entropy(log_std).mean()
        loss = pg + c.value_coef * v_loss - c.entropy_coef * entropy
        parts = {"policy_loss": pg.item(), "value_loss": v_loss.item(), "entropy": entropy.item()}
        if c.mean_reg > 0:
            logits = self.model.mean_logits(z, e)
            loss = loss + c.mean_reg * logits.pow(2).sum(-1).mean()  # per action entry, averaged over states
            parts["mean_logit_abs_max"] = logits.detach().abs().max().item()
        if self.demo_weight > 0:
            if self.demos is None:
                raise ValueError("demo_coef > 0 but no expert transitions were handed over (set_demos)")
            bc = self._demo_loss()
            loss = loss + self.demo_weight * bc
            parts["demo_loss"] = bc.item()
        # the latent's spread over the minibatch: the untrained one is nearly uniform (~0.004); near 0 later on,
        # it has collapsed to one point and the policy acts the same in every state (BENCHMARKS.md, "Where runs
        # get stuck")
        parts["latent_std"] = z.detach().std(0).mean().item()
        own = ~ro.extras["planned"][:, idx].reshape(-1)  # KL is meaningful on the policy's own samples
        kl = (ratio - 1) - ratio.log()
        parts["approx_kl"] = (kl[own].mean() if own.any() else kl.mean()).item()
        parts["clip_frac"] = ((ratio - 1).abs() > c.clip).float().mean().item()
        if weight is not None:
            parts["behaviour_weight"] = weight[:, idx].mean().item()
        if c.world_model_loss:
            wm, cons, rew = self._world_model_loss(ro, idx, z.view(T, n, -1), e.view(T, n, -1))
            loss = loss + wm
            parts.update(consistency_loss=cons, reward_loss=rew)
        return loss, parts

    def _adapt_lr(self, kl: float) -> None:
        c = self.cfg
        if c.desired_kl <= 0:
            return
        for group in self.optim.param_groups:
            if kl > 2.0 * c.desired_kl:
                group["lr"] = max(group["lr"] / 1.5, 1e-5)
            elif kl < 0.5 * c.desired_kl:
                group["lr"] = min(group["lr"] * 1.5, 1e-2)

    def _world_model_loss(
        self, ro: Rollout, idx: torch.Tensor, z: torch.Tensor, e: torch.Tensor
    ) -> tuple[torch.Tensor, float, float]:
        """Multi-step latent consistency (targets: the stop-gradient latents of the next observations in the
        same sequence) and reward prediction, rho-discounted, masked after episode ends."""
        c = self.cfg
        T = z.shape[0]
        H = min(c.model_horizon, T - 1)
        done = (ro.terminated[:, idx] + ro.truncated[:, idx]).clamp(max=1.0)
        actions, rewards = ro.actions[:, idx], ro.rewards[:, idx]
        zp = z[: T - H]
        alive = torch.ones(T - H, z.shape[1])
        cons = torch.zeros(())
        rew = torch.zeros(())
        for k in range(H):
            a = actions[k : T - H + k]
            ek = e[k : T - H + k]
            r_logits = self.model.reward_logits(zp, a, ek)
            rew = rew + c.rho**k * (alive * self.bins.loss(r_logits, rewards[k : T - H + k])).mean()
            alive = alive * (1.0 - done[k : T - H + k])  # the next latent exists only within the episode
            zp = self.model.next(zp, a, ek)
            target = z[k + 1 : T - H + k + 1].detach()
            cons = cons + c.rho**k * (alive * ((zp - target) ** 2).mean(-1)).mean()
        loss = c.consistency_coef * cons / H + c.reward_coef * rew / H
        return loss, (cons / H).item(), (rew / H).item()

    # ---------------------------------------------------------------- state
    def state_dict(self) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "optim": self.optim.state_dict(),
            "bonus_scale": self.bonus_scale.state_dict(),
            "config": asdict(self.cfg),
            "memory": {str(n): m.clone() for n, m in self._memory.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.optim.load_state_dict(state["optim"])
        self.bonus_scale.load_state_dict(state["bonus_scale"])
        self._memory = {int(n): m.clone() for n, m in state.get("memory", {}).items()}
