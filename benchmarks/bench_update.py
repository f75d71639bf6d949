"""Cost of one M3PO / KG-M3PO update on 2 cores, and where it goes (BENCHMARKS.md, "Overlapped collection").

Collects one rollout (16 envs × the agent's 64 steps, pick-cube, Franka, inline envs, policy actions), then times
``agent.update`` on it at one intra-op thread (the trainer's ``--update-threads 1``) in CPU seconds, for each
variant: ``eager`` (the default) and ``compile`` (``torch.compile`` of the observation encoder's forward, the
lever that fuses its elementwise ops). The variants alternate, so a busy machine slows both alike. One profiled
update gives the share of the convolutions (forward, backward and the ReLU backward between them). Writes a JSON
to ``benchmarks/results/train-speed/``.

    python benchmarks/bench_update.py --agent kg-m3po --repeats 3
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile

from kgm3po.agents import make_agent
from kgm3po.envs.vector import make_vector_env
from kgm3po.train.collect import RolloutStepper

CONV_OPS = ("aten::convolution_backward", "aten::mkldnn_convolution", "aten::threshold_backward")
"""Profiler rows of the image CNN: its convolutions forward and backward and the ReLU backward between them."""


def build(agent_name: str, variant: str, space, state: dict):
    agent = make_agent(agent_name, space, 7, 6, {"p_plan_start": 0.0})
    agent.load_state_dict(copy.deepcopy(state))
    if variant == "compile":
        enc = agent.model.obs_encoder
        enc.forward = torch.compile(enc.forward)
    return agent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent", choices=["m3po", "kg-m3po"], default="kg-m3po")
    ap.add_argument("--variants", nargs="+", choices=["eager", "compile"], default=["eager", "compile"])
    ap.add_argument("--repeats", type=int, default=3, help="timed updates per variant (after one warm-up)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    obs = "camera+kg" if args.agent == "kg-m3po" else "camera"
    venv = make_vector_env("pick-cube", "franka", num_envs=16, num_workers=0, obs_mode=obs)
    try:
        space = venv.single_observation_space
        collector = make_agent(args.agent, space, 7, 6, {"p_plan_start": 0.0})
        ro, _ = RolloutStepper(venv, seed=0).run(collector, collector.cfg.rollout, np.random.default_rng(0))
    finally:
        venv.close()
    state = collector.state_dict()
    steps = ro.T * ro.N
    agents, warmup = {}, {}
    for v in args.variants:
        agents[v] = build(args.agent, v, space, state)
        c0 = time.process_time()
        agents[v].update(ro)
        warmup[v] = time.process_time() - c0
    cpu: dict[str, list[float]] = {v: [] for v in args.variants}
    for _ in range(args.repeats):
        for v, agent in agents.items():
            c0 = time.process_time()
            agent.update(ro)
            cpu[v].append(time.process_time() - c0)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        agents[args.variants[0]].update(ro)
    rows = {e.key: e.self_cpu_time_total for e in prof.key_averages()}
    total = sum(rows.values())
    result = {
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M"),
        "machine": platform.processor() or platform.machine(),
        "agent": args.agent,
        "env_steps_per_update": steps,
        "threads": 1,
        "warmup_cpu_s": {v: round(s, 2) for v, s in warmup.items()},
        "update_cpu_s": {v: [round(s, 3) for s in ss] for v, ss in cpu.items()},
        "update_cpu_ms_per_env_step": {v: round(1e3 * float(np.median(ss)) / steps, 3) for v, ss in cpu.items()},
        "cnn_share": round(sum(rows.get(k, 0.0) for k in CONV_OPS) / total, 3),
        "top_ops": {k: round(v / total, 3) for k, v in sorted(rows.items(), key=lambda kv: -kv[1])[:8]},
    }
    print(json.dumps(result, indent=1))
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    out = Path(__file__).parent / "results" / "train-speed" / f"{args.agent}-update-cost-{stamp}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
