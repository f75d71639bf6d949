"""Env-step throughput of the batched vector env (docs/architecture.md §11), written to benchmarks/results/env-speed/.

    python benchmarks/bench_env.py            # the BENCHMARKS.md table
    python benchmarks/bench_env.py --quick    # one configuration

Each configuration runs ``kgm3po bench env`` in a fresh process (so earlier runs' GL contexts and caches
do not leak into later ones) and records its JSON; the table printed at the end is what BENCHMARKS.md
quotes, with the machine it ran on.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

CONFIGS = [
    # (robot, obs, num_envs, workers, randomisation)
    ("franka", "camera", 1, 0, "none"),
    ("franka", "camera", 16, 2, "none"),
    ("franka", "camera", 32, 2, "none"),
    ("franka", "camera", 16, 2, "default"),
    ("franka", "state", 16, 2, "default"),
    ("ur5e", "camera", 1, 0, "none"),
    ("ur5e", "camera", 16, 2, "none"),
    ("ur5e", "camera", 16, 2, "default"),
]


def run(robot: str, obs: str, num_envs: int, workers: int, randomisation: str, steps: int) -> dict:
    args = {
        "--task": "pick-cube",
        "--robot": robot,
        "--obs": obs,
        "--num-envs": num_envs,
        "--workers": workers,
        "--steps": steps,
        "--randomisation": randomisation,
    }
    cmd = [sys.executable, "-m", "kgm3po.cli.main", "bench", "env", "--json"]
    for k, v in args.items():
        cmd += [k, str(v)]
    return json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--repeats", type=int, default=3, help="runs per configuration; the median is reported")
    args = p.parse_args()
    rows = []
    for robot, obs, n, w, rand in CONFIGS[1:2] if args.quick else CONFIGS:
        runs = [run(robot, obs, n, w, rand, args.steps if n > 1 else args.steps * 4) for _ in range(args.repeats)]
        runs.sort(key=lambda r: r["steps_per_s"])
        r = dict(runs[len(runs) // 2], all_steps_per_s=[x["steps_per_s"] for x in runs])
        rows.append(r)
        print(
            f"{robot:7s} {obs:7s} DR={rand:8s} envs={n:3d} workers={r['num_workers']} "
            f"median {r['steps_per_s']:8.1f} env-steps/s of {r['all_steps_per_s']} "
            f"{r.get('breakdown_ms_per_step', '')}",
            flush=True,
        )
    out = Path(__file__).parent / "results" / "env-speed" / f"pick-cube-{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"machine": platform.platform(), "processor": platform.processor(), "date": time.strftime("%Y-%m-%d")}
    out.write_text(json.dumps({**meta, "results": rows}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
