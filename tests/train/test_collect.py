"""The rollout stepper's episode bookkeeping: returns, success and the per-term reward sums."""

from __future__ import annotations

import numpy as np

from kgm3po.envs.vector import make_vector_env
from kgm3po.train.collect import RolloutStepper


class RandomAgent:
    def __init__(self, action_dim: int) -> None:
        self.action_dim = action_dim

    def act(self, obs, rng=None):
        return rng.uniform(-1.0, 1.0, (len(obs["proprio"]), self.action_dim)), {}


def test_term_sums_add_up_to_each_episode_return() -> None:
    venv = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=0, obs_mode="state")
    try:
        stepper = RolloutStepper(venv, seed=0)
        episodes, sums = [], []
        for _ in range(4):  # 4 x 16 steps of 2 envs: at least 4 finished 24-step episodes
            _, finished = stepper.run(RandomAgent(7), 16, np.random.default_rng(0))
            episodes += finished
            sums += stepper.term_sums
    finally:
        venv.close()
    assert len(episodes) >= 4 and len(sums) == len(episodes)
    for (ret, _), terms in zip(episodes, sums, strict=True):
        assert {"success", "potential", "collision", "time"} <= set(terms)
        assert np.isclose(sum(terms.values()), ret, atol=1e-6)
    assert min(t["time"] for t in sums) < -0.235  # all 24 steps (-0.01 each): the last from final_info
