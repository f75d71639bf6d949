"""Time to pick-cube success (not a test): KG-M3PO trained until an evaluation reaches a success rate.

    python benchmarks/bench_time_to_success.py                       # seed 0: first-release defaults, then today's
    python benchmarks/bench_time_to_success.py --seeds 0,1 --arms defaults,overlap-coupled
    python benchmarks/bench_time_to_success.py --seeds 1 --arms first-release -- --update-threads 1

Each arm is one ``kgm3po train`` run (KG-M3PO, pick-cube / Franka, 16 envs, the 500k-step budget the
schedules follow) stopped by ``--stop-at-success`` at the first periodic evaluation (every 25k steps,
20 episodes) whose success reaches the target. The time is the run's training time (collection plus
updates, ``eval.json``'s ``wall_s``): evaluations are excluded. Arms: ``first-release`` collects and updates
in turn with one update thread per core (``--no-overlap``); ``defaults`` is today's trainer (overlapped, one
update thread, the decoupled clip); ``overlap-coupled`` overlaps with the clip centred on the acting
weights. Runs go one after the other: run it alone, anything beside it shares the two cores. A run
directory that already holds ``eval.json`` is reported, not re-run. Figures: BENCHMARKS.md ("Training
throughput").
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

ARMS = {"first-release": ["--no-overlap"], "defaults": [], "overlap-coupled": ["--set", "decoupled=false"]}
"""Arm name -> its ``kgm3po train`` switches."""
COMMON = [
    "--agent", "kg-m3po", "--task", "pick-cube", "--robot", "franka", "--num-envs", "16",
    "--steps", "500000", "--eval-every", "25000", "--eval-episodes", "20", "--final-eval-episodes", "50",
    "--checkpoint-every", "25000", "--no-video",
]  # fmt: skip


def run_arm(arm: str, seed: int, target: float, root: Path, extra: list[str]) -> dict:
    out = root / f"tts-{arm}-s{seed}"
    if not (out / "eval.json").is_file():
        cmd = [sys.executable, "-m", "kgm3po.cli.main", "train", *COMMON, *ARMS[arm], *extra]
        cmd += ["--seed", str(seed), "--stop-at-success", str(target), "--out", str(out)]
        if (out / "config.json").is_file():
            cmd.append("--resume")  # its time then counts from the resume only: see "resumed_from"
        subprocess.run(cmd, check=True)
    res = json.loads((out / "eval.json").read_text())
    curve = [(int(r["step"]), float(r["success"])) for r in csv.DictReader((out / "metrics.csv").open())]
    reached = [step for step, success in curve[:-1] if success >= target]  # the last row is the final eval
    return {
        "arm": arm,
        "seed": seed,
        "run": str(out),
        "steps_to_target": reached[0] if reached else None,
        "train_s": res["wall_s"],
        "steps_per_s": res["steps_per_s"],
        "time_shares": res["time_shares"],
        "final_success": res["success_rate"],
        "resumed_from": res["resumed_from"],
        "curve": curve,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", default=",".join(ARMS), help=f"comma-separated, of {', '.join(ARMS)}")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--target", type=float, default=0.8)
    ap.add_argument("--root", type=Path, default=Path("runs"))
    ap.add_argument("--json-out", type=Path, default=None)
    ap.add_argument("extra", nargs="*", help="after --: more kgm3po train arguments (e.g. --update-threads 1)")
    args = ap.parse_args()
    arms = args.arms.split(",")
    unknown = sorted(set(arms) - set(ARMS))
    if unknown:
        raise SystemExit(f"unknown arm(s) {', '.join(unknown)}; valid: {', '.join(ARMS)}")
    seeds = args.seeds.split(",")
    rows = [run_arm(arm, int(seed), args.target, args.root, args.extra) for seed in seeds for arm in arms]
    for r in rows:
        when = "not reached" if r["steps_to_target"] is None else f"{r['steps_to_target']} env steps"
        print(f"{r['arm']:>13} seed {r['seed']}: {when}, {r['train_s']:.0f} s training, {r['steps_per_s']} env-steps/s")
    out = args.json_out or (
        Path(__file__).parent / "results" / "time-to-success" / f"time-to-success-{time.strftime('%Y%m%d-%H%M%S')}.json"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"target": args.target, "command": sys.argv, "runs": rows}, indent=1))
    print(out)


if __name__ == "__main__":
    main()
