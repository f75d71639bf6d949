"""Will a vector env fit in this machine's memory? Checked before a run or benchmark starts.

The figures are steady-state resident memory measured with ``benchmarks/bench_memory.py`` (po-pick-place,
the largest scene; BENCHMARKS.md, "Memory"): a worker process costs a fixed base (Python, torch, MuJoCo,
the GL context) plus a per-env amount that depends on the observation mode.
"""

from __future__ import annotations

import os

import psutil

WORKER_BASE_MIB = 450
"""Resident memory of an env worker process before its envs (MiB)."""
ENV_MIB = {"state": 40, "camera": 110, "camera+kg": 130}
"""Steady-state resident memory per env by observation mode (MiB), rounded up."""
HEADROOM = 0.9
"""Fraction of the available memory a request may use."""


def estimate_mib(num_envs: int, obs_mode: str, workers: int | None = None) -> int:
    """Resident memory of ``num_envs`` envs over ``workers`` processes (None: one per core)."""
    procs = min(num_envs, os.cpu_count() or 1) if workers is None else max(workers, 1)
    return procs * WORKER_BASE_MIB + num_envs * ENV_MIB.get(obs_mode, max(ENV_MIB.values()))


def check_fits(num_envs: int, obs_mode: str, workers: int | None = None, what: str = "--num-envs") -> None:
    """Raise ``ValueError`` (one line) when the envs would not fit in the memory available now."""
    need = estimate_mib(num_envs, obs_mode, workers)
    have = psutil.virtual_memory().available // 2**20
    if need > HEADROOM * have:
        per = ENV_MIB.get(obs_mode, max(ENV_MIB.values()))
        most = max(int((HEADROOM * have - (need - num_envs * per)) // per), 0)  # the workers' base stays
        raise ValueError(
            f"{what} {num_envs} with obs {obs_mode} needs about {need:,} MiB but {have:,} MiB are available; "
            f"at most about {most} envs fit"
        )
