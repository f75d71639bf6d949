"""Shared fixtures: envs are costly to build (~0.3 s), so tests share one per robot where they can."""

from __future__ import annotations

import pytest

from kgm3po.envs import make_env

ROBOTS = ("franka", "ur5e")


@pytest.fixture(scope="session", params=ROBOTS)
def camera_env(request):
    env = make_env("pick-cube", request.param, obs_mode="camera")
    yield env
    env.close()
