"""DreamerV3 learns Gymnasium's Pendulum-v1 through the shared encoder's privileged ``state`` input (slow;
``pytest -m slow``).

The check asks for a mean above −600 over the last 16 episodes of a 12,288-step budget: half way from random
(≈ −1,200) to solved (≈ −150), which no policy that has not learned to swing up reaches. It runs the CPU model
at a replay ratio of 64 with learning rates of 3e-4 for the world model, actor and critic, and the backprop actor
gradient it was verified with (the default is ``reinforce``); the official
1e-4 / 3e-5 / 3e-5 go with a ratio of 512 and left the actor where it started within a CPU budget. Time and
the returns reached: BENCHMARKS.md ("DreamerV3").
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.agents.pendulum import run_pendulum

SETTINGS = {
    "actor_grad": "backprop",
    "learning_starts": 1024,
    "train_ratio": 64,
    "model_lr": 3e-4,
    "actor_lr": 3e-4,
    "critic_lr": 3e-4,
}


@pytest.mark.slow
def test_dreamerv3_learns_pendulum():
    returns = run_pendulum("dreamerv3", SETTINGS, steps=12_288)
    assert np.mean(returns[-16:]) > -600, returns[-16:]
