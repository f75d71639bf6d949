"""Env-step throughput of the batched vector env (DESIGN §10), written to benchmarks/results/.

    python benchmarks/bench_env.py            # the BENCHMARKS.md table: camera and state obs, both robots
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
    # (robot, obs, num_envs, workers)
    ("franka", "camera", 1, 0),
    ("franka", "camera", 16, 2),
    ("franka", "camera", 32, 2),
    ("franka", "state", 16, 2),
    ("ur5e", "camera", 1, 0),
    ("ur5e", "camera", 16, 2),
]


def run(robot: str, obs: str, num_envs: int, workers: int, steps: int) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "kgm3po.cli.main",
        "bench",
        "env",
        "--task",
        "pick-cube",
        "--robot",
        robot,
        "--obs",
        obs,
        "--num-envs",
        str(num_envs),
        "--workers",
        str(workers),
        "--steps",
        str(steps),
        "--json",
    ]
    return json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true")
    p.add_argument("--steps", type=int, default=300)
    args = p.parse_args()
    configs = CONFIGS[1:2] if args.quick else CONFIGS
    rows = []
    for robot, obs, n, w in configs:
        steps = args.steps if n > 1 else args.steps * 4
        rows.append(run(robot, obs, n, w, steps))
        r = rows[-1]
        print(
            f"{robot:7s} {obs:7s} envs={n:3d} workers={r['num_workers']} {r['steps_per_s']:8.1f} env-steps/s "
            f"{r.get('breakdown_ms_per_step', '')}",
            flush=True,
        )
    out = Path(__file__).parent / "results" / f"env_{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "machine": platform.platform(),
                "processor": platform.processor(),
                "date": time.strftime("%Y-%m-%d"),
                "results": rows,
            },
            indent=2,
        )
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
