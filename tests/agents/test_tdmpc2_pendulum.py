"""TD-MPC2 learns a task it must solve: Gymnasium's Pendulum-v1 through the shared encoder's privileged ``state``
input (slow; ``pytest -m slow``).

The check asks for a mean above −400 over the last 16 episodes of a 20,480-step budget (random ≈ −1,200, solved
≈ −150), at the official update-to-data ratio (1) and the official discount heuristic for 200-step episodes
(0.975), the rest the CPU preset. Time and the return reached: BENCHMARKS.md ("TD-MPC2").
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.agents.pendulum import run_pendulum


@pytest.mark.slow
def test_tdmpc2_solves_pendulum():
    returns = run_pendulum(
        "tdmpc2", {"utd": 1.0, "gamma": 0.975, "learning_starts": 1000, "batch_size": 64}, steps=20_480
    )
    assert np.mean(returns[-16:]) > -400, returns[-16:]
