"""Vector envs the agent tests share (two in-process envs of pick-cube / Franka)."""

from __future__ import annotations

import pytest

from kgm3po.envs.vector import make_vector_env


@pytest.fixture(scope="session")
def venv():
    v = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=0, obs_mode="camera")
    yield v
    v.close()


@pytest.fixture(scope="session")
def kg_venv():
    v = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=0, obs_mode="camera+kg")
    yield v
    v.close()
