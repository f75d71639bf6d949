"""What made an artefact: package versions, the code's commit and the machine, recorded in every run's
``settings.json`` and ``summary.json`` and in the calibration file, so results stay tied to the physics and
libraries that produced them (requirements.lock pins them; docs/install.md)."""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGES = ("torch", "mujoco", "numpy", "gymnasium", "ray")
"""The distributions whose versions a run records besides Python and kgm3po."""


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@functools.lru_cache(maxsize=1)
def code_version() -> dict[str, Any]:
    """kgm3po's version, its git commit (short; ``unknown`` outside a checkout) and whether tracked files
    differ from that commit (None outside a checkout)."""
    commit = _git("rev-parse", "--short", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {
        "version": metadata.version("kgm3po"),
        "commit": commit or "unknown",
        "dirty": None if status is None else bool(status),
    }


def package_version(name: str) -> str | None:
    """The installed version of a distribution, or None where it is not installed."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else what ``platform`` says)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance() -> dict[str, Any]:
    """Versions of Python, kgm3po (commit, dirty) and ``PACKAGES``, and the machine's CPU model and cores."""
    return {
        "python": platform.python_version(),
        "kgm3po": code_version(),
        "packages": {name: package_version(name) for name in PACKAGES},
        "machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "arch": platform.machine()},
    }
