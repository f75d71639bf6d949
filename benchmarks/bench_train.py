"""End-to-end training throughput (not a test): short ``kgm3po train`` runs and where their time goes.

    python benchmarks/bench_train.py                      # KG-M3PO pick-cube, planner on and off, 16 envs
    python benchmarks/bench_train.py --agent m3po --steps 8192 --update-threads 1
    python benchmarks/bench_train.py --collect turns,overlap --json-out FILE   # the A/B of ``--overlap``

Two phases for the M3PO agents, each a fresh run: ``planner``: MPPI executed with probability 0.5 throughout
(the start of training); ``policy``: the planner off (training after ``p_plan`` has annealed to 0); other
agents run once with their defaults. Each prints env-steps
per second and the split into env stepping, acting (+ planning) and updates, from the run's ``eval.json``
(the final evaluation is not counted). ``--collect`` runs each phase with collection and updates taking
turns (``--no-overlap``) and/or overlapped (``--overlap``). Run it alone: anything beside it shares the two
cores.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

PHASES = {
    "planner": ["--set", "p_plan_start=0.5", "--set", "p_plan_end=0.5"],
    "policy": ["--set", "planner=false"],
    "default": [],
}
"""Agent settings of each phase (``default``: the agent's own; the only phase for agents without a planner)."""


def run(agent: str, task: str, steps: int, num_envs: int, threads: int, phase: str, collect: str, out: Path) -> dict:
    cmd = [sys.executable, "-m", "kgm3po.cli.main", "train", "--agent", agent, "--task", task, "--robot", "franka"]
    cmd += ["--steps", str(steps), "--num-envs", str(num_envs), "--update-threads", str(threads), "--no-video"]
    cmd += ["--eval-every", str(10 * steps), "--final-eval-episodes", "1", "--checkpoint-every", str(10 * steps)]
    cmd += ["--out", str(out), "--overlap" if collect == "overlap" else "--no-overlap", *PHASES[phase]]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    res = json.loads((out / "eval.json").read_text())
    wall = res["wall_s"]  # the learner's wall time: waiting for rollouts plus updating
    env_s = res["env_s"]
    return {
        "agent": agent,
        "phase": phase,
        "collect": collect,
        "wall_s": wall,
        "steps": res["step"],
        "env_steps_per_s": res["steps_per_s"],
        "ms_per_env_step": {
            "env": round(1e3 * env_s / res["step"], 3),
            "act_and_plan": round(1e3 * res["act_and_plan_s"] / res["step"], 3),
            "update": round(1e3 * res["update_s"] / res["step"], 3),
        },
        "share": {
            "env": round(env_s / wall, 3),
            "act_and_plan": round(res["act_and_plan_s"] / wall, 3),
            "update": round(res["update_s"] / wall, 3),
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent", default="kg-m3po")
    ap.add_argument("--task", default="pick-cube")
    ap.add_argument("--steps", type=int, default=16_384)
    ap.add_argument("--num-envs", type=int, default=16)
    ap.add_argument("--update-threads", type=int, default=0, help="torch threads in updates (0: one per core)")
    ap.add_argument("--phases", default=None, help="comma-separated (default: planner,policy for M3PO agents)")
    ap.add_argument("--collect", default="turns", help="comma-separated: turns, overlap")
    ap.add_argument("--json-out", type=Path, default=None, help="also write every result to this JSON file")
    args = ap.parse_args()
    phases = args.phases or ("planner,policy" if args.agent in ("m3po", "kg-m3po") else "default")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for phase in phases.split(","):
            if phase not in PHASES:
                raise SystemExit(f"unknown phase {phase!r}; valid: {', '.join(PHASES)}")
            for collect in args.collect.split(","):
                if collect not in ("turns", "overlap"):
                    raise SystemExit(f"unknown --collect {collect!r}; valid: turns, overlap")
                out = Path(tmp) / f"{phase}-{collect}"
                res = run(args.agent, args.task, args.steps, args.num_envs, args.update_threads, phase, collect, out)
                results.append(res)
                print(json.dumps(res), flush=True)
    if args.json_out:
        args.json_out.write_text(json.dumps({"argv": sys.argv[1:], "results": results}, indent=1) + "\n")


if __name__ == "__main__":
    main()
