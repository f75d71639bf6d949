"""Shared fixtures: envs are costly to build (~0.3 s), so tests share one per robot where they can; ``cli`` runs
the command line in-process."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from kgm3po.envs import make_env

ROBOTS = ("franka", "ur5e")


@pytest.fixture(scope="session", params=ROBOTS)
def camera_env(request):
    env = make_env("pick-cube", request.param, obs_mode="camera")
    yield env
    env.close()


@pytest.fixture
def cli(capsys: pytest.CaptureFixture) -> Callable[..., tuple[int, str]]:
    """``cli(*args)`` -> (exit code, stderr) of ``kgm3po *args`` run in-process through ``main``, for commands
    refused before any work starts (a subprocess costs ~5 s of imports; the installed entry point's exit code is
    checked in tests/cli)."""
    from kgm3po.cli.main import main

    def run(*args: str) -> tuple[int, str]:
        capsys.readouterr()
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse's own errors
            code = exc.code
        return code, capsys.readouterr().err

    return run
