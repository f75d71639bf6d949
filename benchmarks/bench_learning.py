"""Learning benchmarks of issue 5 (not tests): long ``kgm3po train`` runs and their curves.

    python benchmarks/bench_learning.py pick-cube     # KG-M3PO, pick-cube / Franka, 1M env steps
    python benchmarks/bench_learning.py po-pick       # KG-M3PO vs M3PO, po-pick / Franka, 500k each
    python benchmarks/bench_learning.py plot RUN...   # curves of run directories -> benchmarks/results/*.png

Each run writes ``runs/bench-<name>``; an interrupted run continues with the same command (``--resume``
is added when the run directory already has a checkpoint), so a budget can span several sessions.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from kgm3po.train.curves import plot_curves

RUNS = {
    "pick-cube": [("kg-m3po", "pick-cube", 1_000_000)],
    "po-pick": [("kg-m3po", "po-pick", 500_000), ("m3po", "po-pick", 500_000)],
}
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


def run(agent: str, task: str, steps: int) -> Path:
    out = Path("runs") / f"bench-{agent}-{task}"
    cmd = [
        sys.executable,
        "-m",
        "kgm3po.cli.main",
        "train",
        "--agent",
        agent,
        "--task",
        task,
        "--steps",
        str(steps),
        "--out",
        str(out),
        *COMMON,
    ]
    if (out / "checkpoints").is_dir() and any((out / "checkpoints").glob("ckpt_*.pt")):
        cmd.append("--resume")
    subprocess.run(cmd, check=True)
    return out


def main() -> None:
    what = sys.argv[1] if len(sys.argv) > 1 else "pick-cube"
    if what == "plot":
        runs = [Path(p) for p in sys.argv[2:]]
        png = Path(__file__).parent / "results" / f"curves-{time.strftime('%Y%m%d-%H%M%S')}.png"
        print(plot_curves(runs, png))
        return
    if what not in RUNS:
        raise SystemExit(f"unknown benchmark {what!r}; valid: {', '.join(RUNS)}, plot")
    outs = [run(*spec) for spec in RUNS[what]]
    png = Path(__file__).parent / "results" / f"curves-{what}.png"
    print(plot_curves(outs, png, title=f"{what} / Franka"))


if __name__ == "__main__":
    main()
