"""TD-MPC2 learns a task it must solve: Gymnasium's Pendulum-v1 through the shared encoder's privileged ``state``
input (slow; ``pytest -m slow``).

A uniform-random policy scores about −1,200 per 200-step episode and a solved one about −150; the check asks
for a mean above −400 over the last 16 episodes of a 20,480-step budget, at the official update-to-data ratio
(1) and the official discount heuristic for 200-step episodes (0.975), the rest the CPU preset. Time and the
return reached: BENCHMARKS.md ("TD-MPC2").
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from kgm3po.agents import make_agent
from kgm3po.agents.rollout import Rollout
from tests.agents.test_sac_pendulum import SPACE, as_obs

N, T, STEPS = 8, 8, 20_480


def run_pendulum(overrides: dict, steps: int = STEPS, seed: int = 0) -> list[float]:
    """Train TD-MPC2 on ``N`` Pendulum envs for ``steps`` env steps; the finished episodes' returns in order."""
    torch.manual_seed(seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        envs = gym.vector.SyncVectorEnv(
            [lambda: gym.make("Pendulum-v1") for _ in range(N)], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
        )
        agent = make_agent("tdmpc2", SPACE, 1, 1, {"rollout": T, **overrides})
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
                    agent.episodes_ended(done)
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


@pytest.mark.slow
def test_tdmpc2_solves_pendulum():
    returns = run_pendulum({"utd": 1.0, "gamma": 0.975, "learning_starts": 1000, "batch_size": 64})
    assert np.mean(returns[-16:]) > -400, returns[-16:]
