"""Cost of TD-MPC2's gradient step and MPPI plan per model size and observation regime (BENCHMARKS.md, "TD-MPC2").

Fills a replay buffer from pick-cube (Franka) with uniform-random actions, then times ``gradient_step`` at the
given batch and one ``act`` for ``--envs`` envs with the preset's MPPI budget, at one intra-op thread (the
trainer's ``--update-threads 1``). Writes a JSON to ``benchmarks/results/``.

    python benchmarks/bench_tdmpc2.py --obs camera camera+kg state --steps 10
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

from kgm3po.agents import make_agent
from kgm3po.envs.vector import make_vector_env
from kgm3po.models import obs_to_torch
from kgm3po.train.collect import RolloutStepper

PRESETS = {
    "cpu": {},
    "official-5m": {
        "size": "5m",
        "batch_size": 256,
        "plan.samples": 512,
        "plan.iterations": 6,
        "plan.elites": 64,
        "plan.policy_samples": 24,
    },
}


def measure(obs_mode: str, preset: str, steps: int, envs: int) -> dict:
    venv = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=0, obs_mode=obs_mode)
    try:
        agent = make_agent("tdmpc2", venv.single_observation_space, 7, 6, {**PRESETS[preset], "learning_starts": 64})
        rng, stepper = np.random.default_rng(0), RolloutStepper(venv, seed=0)
        for _ in range(4):
            agent.store(stepper.run(agent, 32, rng)[0])
        agent.env_steps = agent.cfg.learning_starts
        agent.gradient_step()  # warm-up
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            agent.gradient_step()
        update_s = (time.perf_counter() - t0) / steps
        update_cpu = (time.process_time() - c0) / steps
        obs = obs_to_torch(venv.reset(seed=0)[0])
        batch = {k: _repeat(v, envs // 2) for k, v in obs.items()}
        agent.act(batch, rng=rng)
        t0 = time.perf_counter()
        for _ in range(steps):
            agent.act(batch, rng=rng)
        act_s = (time.perf_counter() - t0) / steps
    finally:
        venv.close()
    params = sum(p.numel() for p in agent.model.parameters())
    return {
        "obs": obs_mode,
        "preset": preset,
        "params": params,
        "batch_size": agent.cfg.batch_size,
        "update_ms": 1000 * update_s,
        "update_cpu_ms": 1000 * update_cpu,
        "act_ms": 1000 * act_s,
        "envs": envs,
        "mppi": f"{agent.cfg.plan.samples}x{agent.cfg.plan.iterations}",
    }


def _repeat(x, k: int):
    if isinstance(x, dict):
        return {n: _repeat(v, k) for n, v in x.items()}
    return x.repeat(k, *([1] * (x.dim() - 1)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--obs", nargs="+", default=["camera", "camera+kg", "state"])
    ap.add_argument("--presets", nargs="+", default=list(PRESETS), choices=list(PRESETS))
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--envs", type=int, default=16, help="envs planned for at once (the cpu budget's 16)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    rows = []
    for obs in args.obs:
        for preset in args.presets:
            row = measure(obs, preset, args.steps, args.envs)
            rows.append(row)
            print(json.dumps(row))
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    out = Path(__file__).parent / "results" / f"tdmpc2-cost-{stamp}.json"
    out.write_text(json.dumps({"machine": platform.processor() or platform.machine(), "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
