"""Resident memory of the vector env's workers over a long random-action run (target: flat RSS, no growth).

python benchmarks/bench_memory.py [--task pick-place] [--obs camera+kg] [--envs 16] [--rounds 8] [--steps 250]

Prints one line per round and writes the rounds, the failed (retried) resets and the machine to
``benchmarks/results/memory/<task>-<obs>-<time>.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from kgm3po.envs.vector import make_vector_env


def rss_mib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) // 1024
    return -1


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--task", default="pick-place")
    p.add_argument("--robot", default="franka")
    p.add_argument("--obs", default="camera+kg", help="observation regime (camera+kg exercises the scene graph)")
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--rounds", type=int, default=8)
    p.add_argument("--steps", type=int, default=250, help="vector steps per round")
    args = p.parse_args()
    venv = make_vector_env(args.task, args.robot, num_envs=args.envs, num_workers=2, obs_mode=args.obs)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    pids = [proc.pid for proc in venv._procs]
    rounds, failures, t0 = [], 0, time.perf_counter()
    for k in range(args.rounds):
        for _ in range(args.steps):
            *_, info = venv.step(rng.uniform(-1, 1, (args.envs, 7)))
            failures += int(np.sum(info.get("reset_failures", 0)))
        workers = [rss_mib(pid) for pid in pids]
        steps = (k + 1) * args.steps * args.envs
        rounds.append({"env_steps": steps, "worker_rss_mib": workers, "main_rss_mib": rss_mib(os.getpid())})
        print(
            f"{steps:7d} env-steps  worker RSS MiB {workers}  main {rounds[-1]['main_rss_mib']}  "
            f"failed resets {failures}",
            flush=True,
        )
    venv.close()
    out = (
        Path(__file__).parent
        / "results"
        / "memory"
        / f"{args.task}-{args.obs.replace('+', '-')}-{time.strftime('%Y%m%d-%H%M%S')}.json"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "command": "python benchmarks/bench_memory.py " + " ".join(f"--{k} {v}" for k, v in vars(args).items()),
        "machine": f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores".strip(),
        "wall_s": round(time.perf_counter() - t0, 1),
        "failed_resets": failures,
        "rounds": rounds,
    }
    out.write_text(json.dumps(record, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
