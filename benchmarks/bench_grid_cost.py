"""What the grid's committed runs cost, per task and agent, from their ``summary.json`` (no training here).

    python benchmarks/bench_grid_cost.py                # the table, and the throughputs the dry run uses
    python benchmarks/bench_grid_cost.py --json FILE    # also written as JSON

A run's core-hours are the CPU time it measured (``kgm3po.train.cost``: the trainer and every process below
it), wherever it recorded one; older runs, all of which ran as one of two side by side on a 2-core machine
and so held one core, count their elapsed time × 1 (their training wall-clock times the evaluation overhead
the grid's log measured, where even that is missing). A run counts as *alone* as the report's cost table
has it (``kgm3po.report.build.company``: recorded, or its CPU time above ``ALONE_CPU_SHARE`` × its elapsed
time). Resumed runs without a cost over every segment are left out. ``SPS_SIDE_BY_SIDE`` in
``kgm3po.reproduce.grid`` holds the median env-steps/s printed here, of the side-by-side runs of a cell where
it has any (an alone run steps faster); BENCHMARKS.md "Reproduction grid" reads the table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections import defaultdict
from pathlib import Path

from kgm3po.report.build import company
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
        cpu_h = s.get("cpu_hours")
        alone = company(s) == "alone"
        out.append({
            "run": f"{f.parent.parent.name}/{f.parent.name}", "agent": s["agent"], "task": s["task"],
            "seed": s["seed"], "commit": s.get("commit"), "elapsed_h": round(elapsed / 3600, 2),
            "core_hours": round(cpu_h if cpu_h is not None else elapsed / 3600, 2), "cpu_hours": cpu_h,
            "alone": alone, "steps_per_s": s["steps_per_s"],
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
    print("| task | agent | n | core-hours per run (each; a: alone) | mean | env-steps/s (median) |")
    print("|---|---|---|---|---|---|")
    table = []
    for (task, agent), cell in sorted(cells.items()):
        hours = [r["core_hours"] for r in cell]
        paired = [r for r in cell if not r["alone"]] or cell
        sps = statistics.median(r["steps_per_s"] for r in paired)
        table.append({
            "task": task, "agent": agent, "n": len(cell), "core_hours": hours, "sps_median": sps,
            "sps_from_alone_runs": paired is cell and any(r["alone"] for r in cell),
        })  # fmt: skip
        each = ", ".join(f"{r['core_hours']:.2f}" + (" a" if r["alone"] else "") for r in cell)
        note = " (alone)" if table[-1]["sps_from_alone_runs"] else ""
        print(f"| {task} | {agent} | {len(cell)} | {each} | {statistics.mean(hours):.2f} | {sps:.0f}{note} |")
    print("\nSPS_SIDE_BY_SIDE = {")
    for t in table:
        if t["sps_from_alone_runs"]:  # an alone run's speed is not a side-by-side one's
            print(f'    # ("{t["agent"]}", "{t["task"]}"): alone runs only, keep the side-by-side figure')
        else:
            print(f'    ("{t["agent"]}", "{t["task"]}"): {t["sps_median"]:.1f},')
    print("}")
    if args.json:
        command = "python benchmarks/bench_grid_cost.py" + (f" --json {args.json}" if args.json else "")
        doc = {"date": time.strftime("%Y-%m-%d"), "command": command, "runs": rows, "cells": table}
        args.json.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
