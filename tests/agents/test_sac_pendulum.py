"""SAC learns a task it must solve: Gymnasium's Pendulum-v1 through the shared encoder's privileged ``state`` input.

A check of the SAC code path apart from the manipulation tasks (slow: 8 min on the 2-core VM beside training
runs; ``pytest -m slow``). Random policy ≈ −1,200 per episode; solved ≈ −150. This setting has
reached −140 at 8k env steps.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from kgm3po.agents import make_agent
from kgm3po.agents.rollout import Rollout

N, T = 8, 8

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


@pytest.mark.slow
def test_sac_solves_pendulum():
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small MLP batches: more threads only spin against the other processes
    try:
        envs = gym.vector.SyncVectorEnv(
            [lambda: gym.make("Pendulum-v1") for _ in range(N)], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
        )
        agent = make_agent("sac", SPACE, 1, 1, {"utd": 1.0, "learning_starts": 1000, "rollout": T})
        rng = np.random.default_rng(0)
        state, _ = envs.reset(seed=0)
        running, returns = np.zeros(N), []
        for _ in range(10_240 // (N * T)):
            ro = Rollout(T, as_obs(state), 1)
            for _ in range(T):
                obs = as_obs(state)
                action, extras = agent.act(obs, rng=rng)
                state, reward, terminated, truncated, info = envs.step(2.0 * action)  # torque range ±2
                running += reward
                done = terminated | truncated
                final = None
                if done.any():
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
    assert np.mean(returns[-16:]) > -400, returns[-16:]
