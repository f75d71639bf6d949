"""Gymnasium's Pendulum-v1 through the agents' dict observations: the learning checks of the off-policy agents
(``test_*_pendulum.py``, slow). A uniform-random policy scores about −1,200 per 200-step episode; solved ≈ −150."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from kgm3po.agents import make_agent
from kgm3po.agents.rollout import Rollout

N, T = 8, 8
"""Envs and steps per env between updates."""

SPACE = gym.spaces.Dict(
    {
        "state": gym.spaces.Box(-np.inf, np.inf, (3,), np.float32),
        "proprio": gym.spaces.Box(-1.0, 1.0, (1,), np.float32),
        "goal": gym.spaces.Box(-1.0, 1.0, (8,), np.float32),
        "task_id": gym.spaces.Box(0.0, 1.0, (1,), np.float32),
    }
)


def as_obs(state: np.ndarray) -> dict[str, torch.Tensor]:
    """Pendulum's (n, 3) observation in the agents' dict form (constant proprio, goal and task one-hot)."""
    n = len(state)
    return {
        "state": torch.as_tensor(state, dtype=torch.float32),
        "proprio": torch.zeros(n, 1),
        "goal": torch.zeros(n, 8),
        "task_id": torch.ones(n, 1),
    }


def run_pendulum(agent_name: str, overrides: dict, steps: int, seed: int = 0) -> list[float]:
    """Train ``agent_name`` on ``N`` Pendulum envs for ``steps`` env steps at one torch thread; the finished
    episodes' returns in order."""
    torch.manual_seed(seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small MLP batches: more threads only spin against the other processes
    try:
        envs = gym.vector.SyncVectorEnv(
            [lambda: gym.make("Pendulum-v1") for _ in range(N)], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
        )
        agent = make_agent(agent_name, SPACE, 1, 1, {"rollout": T, **overrides})
        ended = getattr(agent, "episodes_ended", None)
        rng = np.random.default_rng(seed)
        state, _ = envs.reset(seed=seed)
        running, returns = np.zeros(N), []
        for _ in range(steps // (N * T)):
            ro = Rollout(T, as_obs(state), 1)
            for _ in range(T):
                obs = as_obs(state)
                action, extras = agent.act(obs, rng=rng)
                state, reward, terminated, truncated, info = envs.step(2.0 * action)  # torque range ±2
                running += reward
                done = terminated | truncated
                final = None
                if done.any():
                    if ended is not None:
                        ended(done)
                    final = [
                        {k: v[0] for k, v in as_obs(info["final_obs"][i][None]).items()} if done[i] else None
                        for i in range(N)
                    ]
                    returns += list(running[done])
                    running[done] = 0.0
                ro.add(
                    obs, action, extras, reward, terminated, truncated, as_obs(state), final, done if final else None
                )
            agent.update(ro)
        envs.close()
    finally:
        torch.set_num_threads(threads)
    return returns
