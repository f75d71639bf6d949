"""Cost of a model-based baseline's update and of acting, per preset and observation regime (BENCHMARKS.md,
"Baseline agents: cost").

Fills the agent's replay from pick-cube (Franka) with uniform-random actions, then times one ``gradient_step``
(TD-MPC2: one batch of sub-trajectories; DreamerV3: one batch of sequences, world model + actor + critic) and
one ``act`` for ``--envs`` envs (TD-MPC2: an MPPI plan; DreamerV3: an RSSM filter step and the actor), at one
intra-op thread (the trainer's ``--update-threads 1``). Writes a JSON to ``benchmarks/results/agent-cost/``.

    python benchmarks/bench_agent_cost.py --agent tdmpc2 --obs camera camera+kg state --steps 3
    python benchmarks/bench_agent_cost.py --agent dreamerv3 --obs camera camera+kg state --steps 3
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
    "tdmpc2": {
        "cpu": {},
        "official-5m": {
            "size": "5m",
            "batch_size": 256,
            "plan.samples": 512,
            "plan.iterations": 6,
            "plan.elites": 64,
            "plan.policy_samples": 24,
        },
    },
    "dreamerv3": {
        "cpu": {},
        "official-size1m": {"size": "size1m", "batch_size": 16, "seq_len": 64},
        "official-size12m": {"size": "size12m", "batch_size": 16, "seq_len": 64},
    },
}
"""Per agent: preset name -> ``--set`` overrides (``cpu`` is the default)."""


def measure(agent_name: str, obs_mode: str, preset: str, steps: int, envs: int) -> dict:
    venv = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=0, obs_mode=obs_mode)
    try:
        overrides = {**PRESETS[agent_name][preset], "learning_starts": 64}
        agent = make_agent(agent_name, venv.single_observation_space, 7, 6, overrides)
        rng, stepper = np.random.default_rng(0), RolloutStepper(venv, seed=0)
        for _ in range(4):
            agent.store(stepper.run(agent, 48, rng)[0])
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
    model = agent.model if agent_name == "tdmpc2" else agent.loss
    params = sum(p.numel() for p in model.parameters())
    replayed = agent.cfg.batch_size * (agent.cfg.plan.horizon if agent_name == "tdmpc2" else agent.cfg.seq_len)
    return {
        "agent": agent_name,
        "obs": obs_mode,
        "preset": preset,
        "params": params,
        "batch_size": agent.cfg.batch_size,
        "replayed_steps": replayed,
        "update_ms": 1000 * update_s,
        "update_cpu_ms": 1000 * update_cpu,
        "act_ms": 1000 * act_s,
        "envs": envs,
        "mppi": f"{agent.cfg.plan.samples}x{agent.cfg.plan.iterations}" if agent_name == "tdmpc2" else None,
    }


def _repeat(x, k: int):
    if isinstance(x, dict):
        return {n: _repeat(v, k) for n, v in x.items()}
    return x.repeat(k, *([1] * (x.dim() - 1)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent", choices=list(PRESETS), default="tdmpc2")
    ap.add_argument("--obs", nargs="+", default=["camera", "camera+kg", "state"])
    ap.add_argument("--presets", nargs="+", default=None, help="default: every preset of the agent")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--envs", type=int, default=16, help="envs planned for at once (the cpu budget's 16)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    rows = []
    presets = args.presets or list(PRESETS[args.agent])
    unknown = set(presets) - set(PRESETS[args.agent])
    if unknown:
        ap.error(f"unknown presets {sorted(unknown)}; {args.agent} has {', '.join(PRESETS[args.agent])}")
    for obs in args.obs:
        for preset in presets:
            row = measure(args.agent, obs, preset, args.steps, args.envs)
            rows.append(row)
            print(json.dumps(row))
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    out = Path(__file__).parent / "results" / "agent-cost" / f"{args.agent}-{stamp}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.processor() or platform.machine(), "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
