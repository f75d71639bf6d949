"""What the grid's committed runs cost, per task and agent, from their ``summary.json`` (no training here).

    python benchmarks/bench_grid_cost.py                # the table, and the throughputs the dry run uses
    python benchmarks/bench_grid_cost.py --json FILE    # also written as JSON

Every committed ``cpu``-budget run of M3PO and KG-M3PO ran as one of two runs side by side on a 2-core
machine, so each held one core: its core-hours are its elapsed time × 1. Runs that recorded their elapsed
time and CPU time (``kgm3po.train.cost``) are read from it; older ones from their training wall-clock times
the evaluation overhead the grid's log measured. Resumed runs without a cost over every segment are left
out. ``kgm3po.reproduce.grid.SPS_SIDE_BY_SIDE`` holds the median env-steps/s printed here; BENCHMARKS.md
"Reproduction grid" reads the table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections import defaultdict
from pathlib import Path

from kgm3po.reproduce.grid import EVAL_OVERHEAD

RESULTS = Path(__file__).parent / "results" / "reproduce"
AGENTS = ("m3po", "kg-m3po")


def runs() -> list[dict]:
    """One row per committed run of M3PO / KG-M3PO at the ``cpu`` budget's 500k env steps."""
    out = []
    for f in sorted(RESULTS.glob("*/*/summary.json")):
        s = json.loads(f.read_text())
        if s.get("agent") not in AGENTS or not 500_000 <= s.get("steps", 0) < 510_000:
            continue
        spent_known = s.get("elapsed_s") is not None
        if s.get("resumed_from") is None:  # written before summaries had it: the eval file says
            s["resumed_from"] = json.loads((f.parent / "eval.json").read_text()).get("resumed_from", [])
        if s["resumed_from"] and not spent_known:
            continue
        elapsed = s["elapsed_s"] if spent_known else s["wall_s"] * EVAL_OVERHEAD
        out.append({
            "run": f"{f.parent.parent.name}/{f.parent.name}", "agent": s["agent"], "task": s["task"],
            "seed": s["seed"], "commit": s.get("commit"), "elapsed_h": round(elapsed / 3600, 2),
            "core_hours": round(elapsed / 3600, 2), "cpu_hours": s.get("cpu_hours"),
            "steps_per_s": s["steps_per_s"],
        })  # fmt: skip
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    rows = runs()
    cells: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in rows:
        cells[(r["task"], r["agent"])].append(r)
    print("| task | agent | n | core-hours per run (each) | mean | env-steps/s (median) |")
    print("|---|---|---|---|---|---|")
    table = []
    for (task, agent), cell in sorted(cells.items()):
        hours = [r["core_hours"] for r in cell]
        sps = statistics.median(r["steps_per_s"] for r in cell)
        table.append({"task": task, "agent": agent, "n": len(cell), "core_hours": hours, "sps_median": sps})
        each = ", ".join(f"{h:.2f}" for h in hours)
        print(f"| {task} | {agent} | {len(cell)} | {each} | {statistics.mean(hours):.2f} | {sps:.0f} |")
    print("\nSPS_SIDE_BY_SIDE = {")
    for t in table:
        print(f'    ("{t["agent"]}", "{t["task"]}"): {t["sps_median"]:.1f},')
    print("}")
    if args.json:
        command = "python benchmarks/bench_grid_cost.py" + (f" --json {args.json}" if args.json else "")
        doc = {"date": time.strftime("%Y-%m-%d"), "command": command, "runs": rows, "cells": table}
        args.json.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
