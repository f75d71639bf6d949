"""Scene-graph cost and quality (docs/architecture.md §5, §11), written to benchmarks/results/graph-speed/.

    python benchmarks/bench_kg.py               # throughput, split and quality (about 10 minutes on 2 cores)
    python benchmarks/bench_kg.py --no-quality  # throughput and split only

Throughput: camera-only vs camera+kg through the batched vector env (Franka pick-cube, 16 envs, 2 workers),
each run in a fresh process, the two interleaved, median of ``--repeats``. Split: one env in-process,
``kg_breakdown`` (same actions for both modes, resets included), with the render floor (the wrist's depth +
mask pass and the scan views, which no CPU-side speed-up removes) against the 30 % budget. Quality:
``kgm3po graph-eval`` over 20 scripted-expert episodes per task (Franka, default randomisation) against the
ground-truth source.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

TASKS = ("pick-cube", "pick-place", "open-cabinet", "po-pick", "po-pick-place", "shell-pick")


def cli(*args: str) -> dict:
    cmd = [sys.executable, "-m", "kgm3po.cli.main", *args, "--json"]
    return json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--no-quality", action="store_true")
    args = p.parse_args()
    rates: dict[str, list[float]] = {"camera": [], "camera+kg": []}
    for _ in range(args.repeats):
        for obs in rates:
            r = cli(
                "bench",
                "env",
                "--obs",
                obs,
                "--num-envs",
                "16",
                "--workers",
                "2",
                "--steps",
                str(args.steps),
                "--no-breakdown",
            )
            rates[obs].append(r["steps_per_s"])
    split = cli("bench", "env", "--obs", "camera+kg", "--num-envs", "2", "--steps", "5")["kg"]
    med = {k: statistics.median(v) for k, v in rates.items()}
    result = {
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "machine": f"{platform.processor() or platform.machine()}, {platform.python_version()}",
        "steps_per_s": rates,
        "median_steps_per_s": med,
        "throughput_overhead_pct": round(100 * (med["camera"] / med["camera+kg"] - 1), 1),
        "in_process": split,
        "quality": {}
        if args.no_quality
        else {t: cli("graph-eval", "--task", t, "--episodes", str(args.episodes)) for t in TASKS},
    }
    out = Path(__file__).parent / "results" / "graph-speed" / f"franka-pick-cube-{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(
        f"vector env, 16 envs / 2 workers: camera {med['camera']:.0f}, camera+kg {med['camera+kg']:.0f} "
        f"env-steps/s ({result['throughput_overhead_pct']} % more time per step)"
    )
    print(f"in-process: {json.dumps(split)}")
    budget, floor = 0.30 * split["camera_step_ms"], split["render_floor_ms_per_step"]
    cpu_side = split["kg_step_ms"] - split["camera_step_ms"] - floor
    print(
        f"in-process, the 30 % target: {budget:.3f} ms per step, of which the render floor takes {floor:.3f}; "
        f"the CPU-side graph work would have {budget - floor:.3f} ms and takes {cpu_side:.3f}"
    )
    for task, q in result["quality"].items():
        rel = q["relations"]
        pr = "  ".join(
            f"{r} {rel[r]['precision']}/{rel[r]['recall']}" for r in ("on", "inside", "in_front_of", "behind")
        )
        print(
            f"{task:14s} centre {q['centre_err_m']} m  iou {q['box_iou']}  nodes {q['node_recall']}  {pr}  "
            f"update {q['update_ms']} ms"
        )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
