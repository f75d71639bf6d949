"""Headless GL selection: EGL when it works, OSMesa otherwise; both render the same scene."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from kgm3po.sim import gl

RENDER = (
    "import json, numpy as np; from kgm3po.envs import make_env; "
    "e = make_env('pick-cube', 'franka', randomisation='none'); o, _ = e.reset(seed=0); "
    "import os; print(json.dumps({'gl': os.environ['MUJOCO_GL'], 'mean': float(o['rgb'].mean())}))"
)


def _render_with(backend: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    if backend:
        env["MUJOCO_GL"] = backend
    out = subprocess.run([sys.executable, "-c", RENDER], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "Exception ignored" not in out.stderr, out.stderr  # contexts are freed before teardown
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_auto_selection_and_osmesa_fallback_render_alike():
    auto = _render_with(None)
    osmesa = _render_with("osmesa")
    assert auto["gl"] in gl.VALID and osmesa["gl"] == "osmesa"
    assert abs(auto["mean"] - osmesa["mean"]) < 3.0  # same scene, two rasterisers


def test_failed_egl_probe_falls_back_to_osmesa(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.setattr(gl.subprocess, "run", lambda *a, **k: subprocess.CompletedProcess(a, 1))
    assert gl.select_gl_backend() == "osmesa"
    assert os.environ["PYOPENGL_PLATFORM"] == "osmesa"


def test_unsupported_backend_is_rejected(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    with pytest.raises(ValueError, match="use one of"):
        gl.select_gl_backend()


def test_llvmpipe_rasterises_inline_unless_the_user_chose(monkeypatch):
    monkeypatch.delenv("LP_NUM_THREADS", raising=False)
    gl.select_gl_backend()
    assert os.environ["LP_NUM_THREADS"] == "0"
    monkeypatch.setenv("LP_NUM_THREADS", "2")
    gl.select_gl_backend()
    assert os.environ["LP_NUM_THREADS"] == "2"
