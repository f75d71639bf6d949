"""Learning benchmarks (not tests): long ``kgm3po train`` runs, their curves and docs/architecture.md §9 figures.

    python benchmarks/bench_learning.py pick-cube       # KG-M3PO, pick-cube / Franka, 1M env steps (issue 5)
    python benchmarks/bench_learning.py po-pick         # KG-M3PO vs M3PO, po-pick / Franka, 500k each (issue 5)
    python benchmarks/bench_learning.py ppo-pick-cube   # PPO camera+kg, pick-cube, 1M (issue 6)
    python benchmarks/bench_learning.py sac-pick-cube   # SAC camera+kg, pick-cube, 300k (issue 6)
    python benchmarks/bench_learning.py ppo-po-pick     # PPO camera vs camera+kg, po-pick, 300k each (issue 6)
    python benchmarks/bench_learning.py state-pick-cube # PPO on privileged state, pick-cube, 1M (upper bound)
    python benchmarks/bench_learning.py plot RUN...     # curves of runs -> a PNG in benchmarks/results/learning/

Each run writes ``runs/bench-<agent>-<obs>-<task>``; an interrupted run continues with the same command
(``--resume`` is added when the run directory exists), so a budget can span several invocations.
Extra arguments after ``--`` go to every ``kgm3po train`` call (e.g. ``-- --update-threads 1``).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from kgm3po.report.curves import plot_curves
from kgm3po.train.summary import run_summary

RUNS: dict[str, list[tuple[str, str, str, int]]] = {
    "pick-cube": [("kg-m3po", "camera+kg", "pick-cube", 1_000_000)],
    "po-pick": [("kg-m3po", "camera+kg", "po-pick", 500_000), ("m3po", "camera", "po-pick", 500_000)],
    "ppo-pick-cube": [("ppo", "camera+kg", "pick-cube", 1_000_000)],
    "sac-pick-cube": [("sac", "camera+kg", "pick-cube", 300_000)],
    "ppo-po-pick": [("ppo", "camera", "po-pick", 300_000), ("ppo", "camera+kg", "po-pick", 300_000)],
    "state-pick-cube": [("ppo", "state", "pick-cube", 1_000_000)],
}
"""benchmark -> runs of (agent, obs, task, env-step budget)."""
COMMON = [
    "--robot",
    "franka",
    "--num-envs",
    "16",
    "--eval-every",
    "50000",
    "--eval-episodes",
    "20",
    "--final-eval-episodes",
    "50",
    "--checkpoint-every",
    "25000",
]


def run(agent: str, obs: str, task: str, steps: int, extra: list[str]) -> Path:
    out = Path("runs") / f"bench-{agent}-{obs.replace('+', '-')}-{task}"
    cmd = [sys.executable, "-m", "kgm3po.cli.main", "train", "--agent", agent, "--task", task]
    if agent not in ("m3po", "kg-m3po"):
        cmd += ["--obs", obs]
    cmd += ["--steps", str(steps), "--out", str(out), *COMMON, *extra]
    if (out / "config.json").is_file():  # continue it; a run killed before its first checkpoint restarts at 0
        cmd.append("--resume")
    subprocess.run(cmd, check=True)
    return out


def main() -> None:
    args = sys.argv[1:]
    extra = args[args.index("--") + 1 :] if "--" in args else []
    args = args[: args.index("--")] if "--" in args else args
    what = args[0] if args else "pick-cube"
    if what == "plot":
        runs = [Path(p) for p in args[1:]]
        png = Path(__file__).parent / "results" / "learning" / f"curves-{time.strftime('%Y%m%d-%H%M%S')}.png"
        print(plot_curves(runs, png))
        print(json.dumps({str(r): run_summary(r) for r in runs}, indent=1))
        return
    if what not in RUNS:
        raise SystemExit(f"unknown benchmark {what!r}; valid: {', '.join(RUNS)}, plot")
    outs = [run(*spec, extra) for spec in RUNS[what]]
    png = Path(__file__).parent / "results" / "learning" / f"curves-{what}.png"
    print(plot_curves(outs, png, title=f"{what} / Franka"))
    print(json.dumps({str(r): run_summary(r) for r in outs}, indent=1))


if __name__ == "__main__":
    main()
