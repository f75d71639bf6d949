"""Headless OpenGL selection: EGL when it works, OSMesa otherwise, chosen once per process tree.

PyOpenGL binds its platform at import, so the choice must be made before ``mujoco.egl`` or
``mujoco.osmesa`` is imported. An explicit ``MUJOCO_GL`` (``egl`` or ``osmesa``) is respected; otherwise a
short subprocess probes EGL and the answer is written to the environment, so worker processes inherit it
without probing again.

Mesa's software rasteriser (llvmpipe) hands each frame to ``LP_NUM_THREADS`` helper threads (default: one per
core). A 64x64 frame is far too small to split, and on a busy 2-core machine the hand-off waits for the
helpers to be scheduled: a frame's read-back took ~3 ms instead of ~0.3 ms while training runs held the
cores. So unless the user set it, ``LP_NUM_THREADS=0`` (rasterise in the calling thread) is set before the
first context is made.
"""

from __future__ import annotations

import os
import subprocess
import sys

_PROBE = "from mujoco.egl import GLContext; c = GLContext(8, 8); c.make_current(); c.free()"
VALID = ("egl", "osmesa")


def select_gl_backend() -> str:
    """Return the GL backend in use (``egl`` or ``osmesa``), probing on first use."""
    os.environ.setdefault("LP_NUM_THREADS", "0")
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen and chosen not in VALID:
        raise ValueError(f"MUJOCO_GL={chosen!r} is not supported for headless rendering; use one of {VALID}")
    if not chosen:
        env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
        probe = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=60)
        chosen = "egl" if probe.returncode == 0 else "osmesa"
    os.environ["MUJOCO_GL"] = chosen
    os.environ["PYOPENGL_PLATFORM"] = chosen
    return chosen


def gl_context(width: int, height: int):
    """A current offscreen GL context of the selected backend."""
    backend = select_gl_backend()
    if backend == "egl":
        from mujoco.egl import GLContext
    else:
        from mujoco.osmesa import GLContext
    ctx = GLContext(width, height)
    ctx.make_current()
    return ctx
