"""Resident memory of the vector env's workers over a run (DESIGN §10: flat RSS, no growth).

python benchmarks/bench_memory.py [--task pick-place] [--obs camera+kg] [--envs 16] [--rounds 8] [--steps 250]
"""

from __future__ import annotations

import argparse
import os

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
    for k in range(args.rounds):
        for _ in range(args.steps):
            venv.step(rng.uniform(-1, 1, (args.envs, 7)))
        workers = [rss_mib(pid) for pid in pids]
        print(
            f"{(k + 1) * args.steps * args.envs:7d} env-steps  worker RSS MiB {workers}  main {rss_mib(os.getpid())}",
            flush=True,
        )
    venv.close()


if __name__ == "__main__":
    main()
