"""Process-tree helpers of the Ray tests: which processes a test started, and whether they are gone."""

from __future__ import annotations

import os
import time

import psutil

RAY_MARKERS = ("raylet", "gcs_server", "ray::", "default_worker", "plasma", "site-packages/ray/")


def command(p: psutil.Process) -> str:
    try:
        return f"{p.name() or ''} {' '.join(p.cmdline() or [])}"[:200]
    except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
        return ""


def is_ray(text: str) -> bool:
    # an env-worker forkserver's sys.path merely names Ray's folder
    return "multiprocessing.forkserver" not in text and any(m in text for m in RAY_MARKERS)


def descendants(root: int, ray_only: bool = False) -> dict[int, str]:
    """pid -> command line of the processes below ``root`` (only Ray's with ``ray_only``): what a test
    started, whatever other jobs on the machine run."""
    try:
        kids = psutil.Process(root).children(recursive=True)
    except psutil.NoSuchProcess:
        return {}
    out = {p.pid: command(p) for p in kids}
    return {pid: text for pid, text in out.items() if text and (is_ray(text) or not ray_only)}


def ray_procs_of_session(sid: int) -> dict[int, str]:
    """The Ray processes of one process session (a command started with ``start_new_session``)."""
    out = {}
    for p in psutil.process_iter():
        try:
            if os.getsid(p.pid) != sid:
                continue
        except (ProcessLookupError, PermissionError):
            continue
        if is_ray(text := command(p)):
            out[p.pid] = text
    return out


def alive(procs: dict[int, str]) -> dict[int, str]:
    """The processes of ``procs`` still running (a zombie waiting for its parent counts as exited)."""
    left = {}
    for pid, cmd in procs.items():
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                left[pid] = cmd
        except psutil.NoSuchProcess:
            pass
    return left


def wait_gone(procs: dict[int, str], wait_s: float = 15.0) -> dict[int, str]:
    """Wait up to ``wait_s`` for ``procs`` to exit; returns those still running."""
    deadline = time.time() + wait_s
    while alive(procs) and time.time() < deadline:
        time.sleep(0.2)
    return alive(procs)
