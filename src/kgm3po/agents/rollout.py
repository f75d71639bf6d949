"""On-policy rollout storage: T steps of N envs, observations as nested dicts of tensors."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch


def _alloc(sample: Any, T: int) -> Any:
    if isinstance(sample, dict):
        return {k: _alloc(v, T) for k, v in sample.items()}
    t = torch.as_tensor(np.asarray(sample))
    return torch.zeros((T, *t.shape), dtype=t.dtype)


def _leaves(obs: Any):
    if isinstance(obs, dict):
        for v in obs.values():
            yield from _leaves(v)
    else:
        yield obs


def _write(store: Any, t: int, value: Any, env: int | None = None) -> None:
    """``store[t] = value`` (a batch), or ``store[t, env] = value`` (one env's observation)."""
    if isinstance(store, dict):
        for k in store:
            _write(store[k], t, value[k], env)
        return
    v = torch.as_tensor(np.asarray(value))
    if env is None:
        store[t] = v
    else:
        store[t, env] = v


def index(obs: Any, idx: Any) -> Any:
    """``obs[idx]`` through nested dicts."""
    if isinstance(obs, dict):
        return {k: index(v, idx) for k, v in obs.items()}
    return obs[idx]


def next_step(
    ro: Rollout, stored: torch.Tensor, fn: Callable[..., torch.Tensor], *per_step: torch.Tensor
) -> torch.Tensor:
    """A per-step quantity of the true next observations, (T, N, ...): within an episode the ``stored`` value of
    the next step (computed at act time with the same parameters), ``fn(next_obs, *per_step)`` freshly at
    episode ends (the final observation, not the reset one) and for the rollout's last step; ``per_step`` are
    (T, N, ...) tensors taken at the same (t, n), e.g. a recurrent memory after the step."""
    out = torch.empty_like(stored)
    out[:-1] = stored[1:]
    need = (ro.terminated + ro.truncated) > 0
    need[-1] = True
    t, n = need.nonzero(as_tuple=True)
    with torch.no_grad():
        out[t, n] = fn(index(ro.next_obs, (t, n)), *(x[t, n] for x in per_step))
    return out


def flatten(obs: Any) -> Any:
    """Merge the two leading (time, env) dimensions."""
    if isinstance(obs, dict):
        return {k: flatten(v) for k, v in obs.items()}
    return obs.reshape(-1, *obs.shape[2:])


class Rollout:
    """``obs[t]``, the action taken, the agent's per-step ``extras`` (log-probability, value, latent …), the
    reward, and ``next_obs[t]`` — the true next observation (the final one of a finished episode, not the
    reset one)."""

    stale: bool = False
    """Acted by weights older than the learner's at this update (``--overlap``: one update old), so the stored
    log-probabilities, values and latents are the acting copy's (``M3POConfig.decoupled``)."""

    def __init__(self, T: int, obs_batch: dict, action_dim: int) -> None:
        """``obs_batch``: one batched observation (leading dim = number of envs) giving shapes and dtypes."""
        num_envs = len(next(iter(_leaves(obs_batch))))
        self.T, self.N = T, num_envs
        self.obs = _alloc(obs_batch, T)
        self.next_obs = _alloc(obs_batch, T)
        self.actions = torch.zeros(T, num_envs, action_dim)
        self.extras: dict[str, torch.Tensor] = {}
        self.rewards = torch.zeros(T, num_envs)
        self.terminated = torch.zeros(T, num_envs)
        self.truncated = torch.zeros(T, num_envs)
        self.t = 0

    def add(self, obs, action, extras, reward, terminated, truncated, next_obs, final_obs, final_mask) -> None:
        t = self.t
        _write(self.obs, t, obs)
        _write(self.next_obs, t, next_obs)
        if final_mask is not None:  # the vector env gives one dict per finished env (SAME_STEP autoreset)
            for i in np.flatnonzero(final_mask):
                _write(self.next_obs, t, final_obs[i], int(i))
        self.actions[t] = torch.as_tensor(action, dtype=torch.float32)
        for k, v in extras.items():
            if k not in self.extras:
                self.extras[k] = torch.zeros(self.T, *v.shape, dtype=v.dtype)
            self.extras[k][t] = v
        self.rewards[t] = torch.as_tensor(reward, dtype=torch.float32)
        self.terminated[t] = torch.as_tensor(terminated, dtype=torch.float32)
        self.truncated[t] = torch.as_tensor(truncated, dtype=torch.float32)
        self.t += 1

    @property
    def full(self) -> bool:
        return self.t == self.T

    def clear(self) -> None:
        self.t = 0


def _cat(parts: list[Any]) -> Any:
    if isinstance(parts[0], dict):
        return {k: _cat([p[k] for p in parts]) for k in parts[0]}
    return torch.cat(parts, dim=1)


def concat(rollouts: list[Rollout]) -> Rollout:
    """One rollout of the given ones side by side along the env axis (same T; observations and extras too)."""
    if not rollouts:
        raise ValueError("concat needs at least one rollout")
    T = rollouts[0].T
    if any(r.T != T for r in rollouts) or any(r.t != r.T for r in rollouts):
        raise ValueError(f"concat needs full rollouts of one length, got T={[r.T for r in rollouts]}")
    keys = set(rollouts[0].extras)
    if any(set(r.extras) != keys for r in rollouts):
        raise ValueError("concat needs rollouts with the same extras")
    out = Rollout.__new__(Rollout)
    out.T, out.N, out.t = T, sum(r.N for r in rollouts), T
    for name in ("obs", "next_obs", "actions", "rewards", "terminated", "truncated"):
        setattr(out, name, _cat([getattr(r, name) for r in rollouts]))
    out.extras = {k: _cat([r.extras[k] for r in rollouts]) for k in rollouts[0].extras}
    out.stale = any(r.stale for r in rollouts)
    return out
