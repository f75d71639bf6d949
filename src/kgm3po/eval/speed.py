"""Env-step throughput and where the time goes (physics, IK, render)."""

from __future__ import annotations

import os
import time

import mujoco
import numpy as np

from kgm3po.envs.registry import make_env
from kgm3po.envs.vector import make_vector_env
from kgm3po.sim.gl import select_gl_backend


def step_breakdown(
    task: str, robot: str, steps: int = 200, render_quality: str = "fast", seed: int = 0, **env_kwargs
) -> dict:
    """Mean milliseconds per env step of IK, physics, wrist render and everything else, one env in-process."""
    env = make_env(task, robot, obs_mode="camera", render_quality=render_quality, **env_kwargs)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    sim = env.sim
    cam = sim.model.camera("wrist").id
    parts = {"ik_ms": 0.0, "physics_ms": 0.0, "render_ms": 0.0}
    t_total = 0.0
    for _ in range(steps):
        a = rng.uniform(-1, 1, 7)
        t0 = time.perf_counter()
        sim.controller.command(sim.data, a)
        t1 = time.perf_counter()
        mujoco.mj_step(sim.model, sim.data, nstep=sim.scene.config.substeps)
        t2 = time.perf_counter()
        sim.render(cam, mode=render_quality)
        t3 = time.perf_counter()
        parts["ik_ms"] += t1 - t0
        parts["physics_ms"] += t2 - t1
        parts["render_ms"] += t3 - t2
    env.reset(seed=seed)
    for _ in range(steps):
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 7))
        t_total += time.perf_counter() - t0
        if term or trunc:
            env.reset()
    env.close()
    out = {k: 1e3 * v / steps for k, v in parts.items()}
    out["env_step_ms"] = 1e3 * t_total / steps
    out["other_ms"] = max(0.0, out["env_step_ms"] - out["ik_ms"] - out["physics_ms"] - out["render_ms"])
    return {k: round(v, 4) for k, v in out.items()}


def bench_env(
    task: str,
    robot: str,
    obs: str,
    num_envs: int,
    steps: int,
    num_workers: int | None = None,
    render_quality: str = "fast",
    seed: int = 0,
    warmup: int = 10,
    breakdown: bool = True,
    **env_kwargs,
) -> dict:
    """Env-steps per second of a batched vector env under uniform-random actions."""
    if num_envs < 1 or steps < 1:
        raise ValueError(f"num_envs and steps must be >= 1, got {num_envs} and {steps}")
    venv = make_vector_env(
        task,
        robot,
        num_envs=num_envs,
        num_workers=num_workers,
        obs_mode=obs,
        render_quality=render_quality,
        **env_kwargs,
    )
    rng = np.random.default_rng(seed)
    venv.reset(seed=seed)
    for _ in range(warmup):
        venv.step(rng.uniform(-1, 1, (num_envs, 7)))
    t0 = time.perf_counter()
    for _ in range(steps):
        venv.step(rng.uniform(-1, 1, (num_envs, 7)))
    wall = time.perf_counter() - t0
    workers = len(venv._procs)
    venv.close()
    result = {
        "task": task,
        "robot": robot,
        "obs": obs,
        "render_mode": render_quality if obs == "camera" else "none",
        "num_envs": num_envs,
        "num_workers": workers,
        "steps": steps,
        "env_steps": steps * num_envs,
        "wall_s": round(wall, 3),
        "steps_per_s": round(steps * num_envs / wall, 1),
        "cores": os.cpu_count(),
        "mujoco": mujoco.__version__,
        "gl": select_gl_backend() if obs == "camera" else "none",
        "randomisation": env_kwargs.get("randomisation", "default"),
    }
    if breakdown and obs == "camera":
        result["breakdown_ms_per_step"] = step_breakdown(
            task, robot, render_quality=render_quality, seed=seed, **env_kwargs
        )
    return result
