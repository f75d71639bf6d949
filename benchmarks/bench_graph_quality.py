"""Scene-graph quality on scripted-expert episodes (docs/architecture.md §11), written to
benchmarks/results/graph-quality/.

    python benchmarks/bench_graph_quality.py                              # six tasks, 20 episodes each
    python benchmarks/bench_graph_quality.py --per-episode po-pick-place  # one task, one line per episode

The six-task file is what ``kgm3po graph-eval --task T --robot franka --episodes T`` gives for every task
(perception against the simulator-geometry source on the same wrist frames, seeds 0..N-1, default
randomisation); the per-episode file splits one task's figure by reset seed, to find the episodes that
carry its error. BENCHMARKS.md "Scene graph: quality" reads both.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from kgm3po.measure.graph_quality import evaluate_graph
from kgm3po.provenance import provenance
from kgm3po.tasks import TASKS

OUT = Path(__file__).parent / "results" / "graph-quality"


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--robot", default="franka")
    p.add_argument("--per-episode", metavar="TASK", help="one task, one result per reset seed")
    args = p.parse_args()
    if args.per_episode:
        rows = []
        for seed in range(args.episodes):
            r = evaluate_graph(args.per_episode, args.robot, 1, seed=seed)
            rows.append({k: r[k] for k in ("steps", "centre_err_m", "centre_err_by_node_m")} | {"seed": seed})
            print(f"seed {seed:2d}: {r['steps']} steps, centre {r['centre_err_m']} m", flush=True)
        command = f"python benchmarks/bench_graph_quality.py --per-episode {args.per_episode}"
        result = {"date": time.strftime("%Y-%m-%d"), "command": command, "provenance": provenance(), "episodes": rows}
        out = OUT / f"{args.per_episode}-per-episode.json"
    else:
        results = []
        for task in TASKS:
            r = evaluate_graph(task, args.robot, args.episodes)
            results.append(r)
            rel = r["relations"]
            pr = "  ".join(f"{k} {rel[k]['precision']}/{rel[k]['recall']}" for k in ("on", "inside", "in_front_of"))
            print(f"{task:14s} centre {r['centre_err_m']} m  {pr}", flush=True)
        command = "python benchmarks/bench_graph_quality.py"
        result = {"date": time.strftime("%Y-%m-%d"), "command": command, "provenance": provenance(), "results": results}
        out = OUT / f"{args.robot}-{args.episodes}-expert-episodes.json"
    OUT.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
