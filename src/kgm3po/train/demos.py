"""The scripted expert's transitions for an agent that learns from demonstrations (M3PO's ``demo_coef``).

The expert plays ``episodes`` episodes from the task's own resets (training split, the run's randomisation
and graph settings, no curriculum) with seeds of their own, so a resumed run plays the same ones again; the
observations and clipped actions of the episodes it finishes successfully are what the agent imitates, in
order, with each episode's length (an agent with memory replays them as sequences).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from kgm3po.envs.registry import make_env
from kgm3po.eval.rollouts import Transition, play, policy_fn
from kgm3po.models import obs_to_torch

DEMOS_NAME = "demos.json"
"""Beside a run that learns from demonstrations: how many expert episodes it played, succeeded and gave."""
DEMO_SEED = 500_000
"""Episode ``k`` of a run with seed ``s`` resets with ``DEMO_SEED + 1000 * s + k`` (evaluation uses 100,000 on)."""


def _copy(obs: Any) -> Any:
    if isinstance(obs, dict):
        return {k: _copy(v) for k, v in obs.items()}
    return np.array(obs, copy=True)


def _stack(items: list[Any]) -> Any:
    if isinstance(items[0], dict):
        return {k: _stack([it[k] for it in items]) for k in items[0]}
    return np.stack(items)


def _expert_episode(env: Any, seed: int, policy_seed: int) -> tuple[bool, list[tuple[dict, np.ndarray]]]:
    """(success, (observation, clipped action) per step) of one scripted-expert episode from ``seed``."""
    expert_act, expert_reset = policy_fn(env, "expert", policy_seed)
    seen: list[tuple[dict, np.ndarray]] = []
    before: list[dict] = []  # the observation the next action is taken in

    def on_step(_: Any, t: Transition) -> None:
        if t.action is not None:
            seen.append((before[-1], t.action))
        before.append(_copy(t.obs))

    def act(_obs: dict) -> np.ndarray:
        return np.clip(expert_act(), -1.0, 1.0).astype(np.float32)

    stats = play(env, act, [seed], on_reset=expert_reset, on_step=on_step)
    return stats.successes[0], seen


def expert_demos(cfg: Any, episodes: int) -> tuple[dict[str, Any], torch.Tensor, torch.Tensor, dict[str, int]]:
    """(observations batched as tensors, actions (D, A), episode lengths (E,), counts) of the expert's
    successful episodes on the run's tasks (``TrainConfig``; episodes interleaved over its tasks), one episode
    after another. The global torch and NumPy random states are left as they were, so a run's own stream does
    not depend on the demonstrations."""
    obs_out: list[dict] = []
    act_out: list[np.ndarray] = []
    lengths: list[int] = []
    ok = 0
    np_state = np.random.get_state()
    with torch.random.fork_rng(devices=[]):
        envs = {t: make_env(t, cfg.robot, obs_mode=cfg.obs, **cfg.env_settings) for t in cfg.tasks}
        for k in range(episodes):
            env = envs[cfg.tasks[k % len(cfg.tasks)]]
            success, seen = _expert_episode(env, DEMO_SEED + 1000 * cfg.seed + k, cfg.seed)
            if success:
                ok += 1
                obs_out += [o for o, _ in seen]
                act_out += [a for _, a in seen]
                lengths.append(len(seen))
        for env in envs.values():
            env.close()
    np.random.set_state(np_state)
    counts = {"episodes": episodes, "successful": ok, "transitions": len(act_out)}
    if not act_out:
        return {}, torch.zeros(0, 0), torch.zeros(0, dtype=torch.long), counts
    return obs_to_torch(_stack(obs_out)), torch.as_tensor(np.stack(act_out)), torch.tensor(lengths), counts
