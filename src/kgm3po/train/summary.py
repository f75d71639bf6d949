"""A run's figures from its ``metrics.csv`` and ``eval.json``: final score, AUC, steps to a threshold, and the
``summary.json`` the trainer writes at the end (docs/architecture.md §9)."""

from __future__ import annotations

import os
import platform
from pathlib import Path
from typing import Any

from kgm3po.provenance import code_version, provenance
from kgm3po.train.run_dir import load_config, read_json
from kgm3po.train.run_log import read_metrics


def run_summary(run: Path, threshold: float = 600.0) -> dict[str, dict[str, float | int | None]]:
    """Per task: final score (mean normalised score of the last 3 evaluations), AUC (mean normalised score
    over every evaluation point), steps to ``threshold`` (None when never reached), last success rate."""
    cfg = load_config(run)
    rows = read_metrics(run)
    out: dict[str, dict[str, float | int | None]] = {}
    for task in sorted({r.get("task") or cfg["task"] for r in rows}):
        mine = sorted((r for r in rows if (r.get("task") or cfg["task"]) == task), key=lambda r: r["step"])
        scores = [float(r["normalized_score"]) for r in mine]
        reached = [int(r["step"]) for r in mine if float(r["normalized_score"]) >= threshold]
        out[task] = {
            "evaluations": len(mine),
            "last_step": int(mine[-1]["step"]),
            "success": float(mine[-1]["success"]),
            "final_score": sum(scores[-3:]) / len(scores[-3:]),
            "auc": sum(scores) / len(scores),
            f"steps_to_{threshold:.0f}": reached[0] if reached else None,
        }
    return out


SHARED_CORES = 0.5
"""Average cores the rest of the machine used during a run from which the run counts as ``shared``."""


def run_record(run: Path, threshold: float = 600.0) -> dict[str, Any]:
    """``summary.json`` of a finished run: ``run_summary`` per task plus its mean over tasks, the final
    success, wall-clock, env-steps/s and the shares of env stepping, acting, planning and updates (the last
    segment's), ``core_hours`` (that wall-clock × the machine's cores: what it held, alone), ``cpu_hours``
    (measured over every segment, ``train.cost``), ``others_cpu_hours`` (what the rest of the machine used
    meanwhile) and ``shared`` (it used ``SHARED_CORES`` or more on average: the run had company, e.g. a second
    run side by side; ``None``: not measured), the code's commit and the machine."""
    cfg = load_config(run)
    per_task = run_summary(run, threshold)
    final = read_json(Path(run) / "eval.json") if (Path(run) / "eval.json").is_file() else {}
    key = f"steps_to_{threshold:.0f}"
    reached = [t[key] for t in per_task.values() if t[key] is not None]
    wall = float(final.get("wall_s", 0.0))
    spent = final.get("spent")
    others = spent.get("others_cpu_s") if spent else None
    cores = os.cpu_count() or 1
    return {
        "agent": cfg["agent"],
        "obs": cfg.get("obs", ""),
        "task": cfg["task"],
        "robot": cfg["robot"],
        "seed": cfg["seed"],
        "steps": final.get("step", max((t["last_step"] for t in per_task.values()), default=0)),
        "success": final.get("success_rate"),
        "final_score": _mean([t["final_score"] for t in per_task.values()]),
        "auc": _mean([t["auc"] for t in per_task.values()]),
        key: max(reached) if reached and len(reached) == len(per_task) else None,
        "wall_s": wall,
        "core_hours": round(wall * cores / 3600, 3),
        "cpu_hours": round(spent["cpu_s"] / 3600, 3) if spent else None,
        "elapsed_s": spent["elapsed_s"] if spent else None,
        "others_cpu_hours": round(others / 3600, 3) if others is not None else None,
        "shared": others / spent["elapsed_s"] >= SHARED_CORES if others is not None and spent["elapsed_s"] else None,
        "resumed_from": final.get("resumed_from", []),
        "steps_per_s": final.get("steps_per_s"),
        "time_shares": final.get("time_shares"),
        "tasks": per_task,
        "stages": {task: row.get("stages") for task, row in final.get("tasks", {}).items()},
        "failures": {task: row.get("failure_rate") for task, row in final.get("tasks", {}).items()},
        "commit": code_version()["commit"],
        "machine": f"{platform.machine()}, {cores} cores, {platform.processor() or platform.system()}",
        "provenance": provenance(),
    }


def _mean(xs: list[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None
