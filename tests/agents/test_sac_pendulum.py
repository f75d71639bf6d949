"""SAC learns a task it must solve: Gymnasium's Pendulum-v1 through the shared encoder's privileged ``state`` input.

A check of the SAC code path apart from the manipulation tasks (slow: 8 min on the 2-core VM beside training
runs; ``pytest -m slow``). Random policy ≈ −1,200 per episode; solved ≈ −150. This setting has reached −140 at
8k env steps.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.agents.pendulum import run_pendulum


@pytest.mark.slow
def test_sac_solves_pendulum():
    returns = run_pendulum("sac", {"utd": 1.0, "learning_starts": 1000}, steps=10_240)
    assert np.mean(returns[-16:]) > -400, returns[-16:]
