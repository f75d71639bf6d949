"""Env-step throughput and where the time goes (physics, IK, render)."""

from __future__ import annotations

import os
import time

import mujoco
import numpy as np

from kgm3po.envs.registry import make_env
from kgm3po.envs.resources import check_fits
from kgm3po.envs.vector import make_vector_env
from kgm3po.sim.gl import select_gl_backend
from kgm3po.sim.scene import SCAN_CAMERAS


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


def kg_breakdown(task: str, robot: str, steps: int = 600, seed: int = 0, **env_kwargs) -> dict:
    """What the scene graph adds to an env step, one env in-process: camera-only vs camera+kg step time on
    the same actions (resets included), the split of the difference, and the render floor: the wrist's depth +
    mask pass and the scan views at reset, the part of the graph's cost that no CPU-side speed-up removes."""
    envs = {m: make_env(task, robot, obs_mode=m, **env_kwargs) for m in ("camera", "camera+kg")}
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, 7))
    step_ms = {}
    for mode, env in envs.items():
        env.reset(seed=seed)
        if env.kg is not None:
            env.kg.timing.update({k: 0 for k in env.kg.timing})
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        step_ms[mode] = 1e3 * (time.perf_counter() - t0) / steps
    env = envs["camera+kg"]
    t = env.kg.timing
    sim, cam = env.sim, env.sim.model.camera("wrist").id

    def render_ms(cams: list[int], repeats: int = 200, **kw) -> float:
        """Milliseconds to render all of ``cams`` once (mean over ``repeats``)."""
        t0 = time.perf_counter()
        for _ in range(repeats):
            for c in cams:
                sim.render(c, **kw)
        return 1e3 * (time.perf_counter() - t0) / repeats

    mask_pass = render_ms([cam], depth=True, segmentation="objects") - render_ms([cam])
    scans = [sim.model.camera(c).id for c in SCAN_CAMERAS]
    scan_ms = render_ms(scans, 50, rgb=False, depth=True, segmentation="objects")
    horizon = env.unwrapped.horizon
    for e in envs.values():
        e.close()
    cam_ms, kg_ms = step_ms["camera"], step_ms["camera+kg"]
    # the rendering the graph cannot do without: the wrist's depth + mask pass every step, the scan views once
    # per episode (spread over a full-length episode); what the target leaves for all the CPU-side graph work
    gl_floor = mask_pass + scan_ms / horizon
    split = {
        "depth_and_mask_pass_ms": mask_pass,
        "update_ms": 1e3 * t["update_s"] / steps,
        "refresh_and_tensors_ms": 1e3 * t["refresh_s"] / steps,
        "reset_build_ms_per_step": 1e3 * t["reset_s"] / steps,
        "reset_build_ms": 1e3 * t["reset_s"] / max(t["resets"], 1),
    }
    split["other_ms"] = max(0.0, kg_ms - cam_ms - sum(v for k, v in split.items() if k != "reset_build_ms"))
    return {
        "camera_step_ms": round(cam_ms, 4),
        "kg_step_ms": round(kg_ms, 4),
        "kg_overhead_pct": round(100.0 * (kg_ms / cam_ms - 1.0), 1),
        "split_ms_per_step": {k: round(v, 4) for k, v in split.items()},
        "scan_views_ms_per_reset": round(scan_ms, 4),
        "render_floor_ms_per_step": round(gl_floor, 4),
        "render_floor_pct": round(100.0 * gl_floor / cam_ms, 1),
    }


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
    check_fits(num_envs, obs, num_workers)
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
        "render_mode": render_quality if obs != "state" else "none",
        "num_envs": num_envs,
        "num_workers": workers,
        "steps": steps,
        "env_steps": steps * num_envs,
        "wall_s": round(wall, 3),
        "steps_per_s": round(steps * num_envs / wall, 1),
        "cores": os.cpu_count(),
        "mujoco": mujoco.__version__,
        "gl": select_gl_backend() if obs != "state" else "none",
        "randomisation": env_kwargs.get("randomisation", "default"),
    }
    if breakdown and obs != "state":
        result["breakdown_ms_per_step"] = step_breakdown(
            task, robot, render_quality=render_quality, seed=seed, **env_kwargs
        )
    if breakdown and obs == "camera+kg":
        result["kg"] = kg_breakdown(task, robot, seed=seed, render_quality=render_quality, **env_kwargs)
    return result
