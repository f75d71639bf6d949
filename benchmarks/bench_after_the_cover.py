"""What a trained policy does on an uncover task once the target's cover is off: a replay of a committed run.

    python benchmarks/bench_after_the_cover.py RUN [--episodes 20] [--out FILE]

RUN is a run directory with ``policy.pt`` (e.g. a committed result under ``benchmarks/results/reproduce/``)
of po-pick-place or shell-pick. Its deterministic policy plays the evaluation seeds (``EVAL_SEED``...); per
episode the file records when the cover was cleared, how long the cover was held, the closest the TCP came
to the target cube after that, the gripper opening and the distance at the end, and whether the episode ended
by failure (an object off the table) and at which step. BENCHMARKS.md "Where runs get stuck" reads it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from kgm3po.envs.registry import make_env
from kgm3po.eval.agent import EVAL_SEED, AgentPolicy
from kgm3po.eval.rollouts import Transition, play
from kgm3po.provenance import provenance
from kgm3po.train.trainer import load_run


def replay(run: Path, episodes: int) -> list[dict]:
    cfg, agent = load_run(run)
    if cfg.task not in ("po-pick-place", "shell-pick"):
        raise SystemExit(f"{run}: an uncover task's run is needed (po-pick-place, shell-pick), got {cfg.task}")
    env = make_env(cfg.task, cfg.robot, obs_mode=cfg.obs, **replace(cfg, split="train").env_settings)
    rows: list[dict] = []

    def on_step(env, t: Transition) -> None:
        q = t.info["privileged"]
        if t.step == 0:
            rows.append({"seed": EVAL_SEED + t.episode, "cleared_at_step": None, "cover_held_steps": 0,
                         "closest_after_clear_m": None, "furthest_stage": 0})  # fmt: skip
            return
        row = rows[-1]
        row["cover_held_steps"] += int(q["cover_grasped"] > 0)
        row["furthest_stage"] = max(row["furthest_stage"], int(q["stage"]))
        if q["cleared"] > 0:
            if row["cleared_at_step"] is None:
                row["cleared_at_step"] = t.step
            d = float(q["tcp_to_target"])
            row["closest_after_clear_m"] = round(min(d, row["closest_after_clear_m"] or d), 4)
        if t.done:
            row.update(
                steps=t.step,
                success=bool(q["success"]),
                failed=bool(q["failure"]),
                cover_held_at_end=bool(q["cover_grasped"] > 0),
                tcp_to_target_end_m=round(float(q["tcp_to_target"]), 4),
                gripper_opening_end=round(float(t.obs["proprio"][-1]), 3),
            )

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(EVAL_SEED)
        play(env, AgentPolicy(agent), [EVAL_SEED + k for k in range(episodes)], on_step=on_step)
    env.close()
    return rows


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("run", type=Path)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    rows = replay(args.run, args.episodes)
    cleared = [r for r in rows if r["cleared_at_step"] is not None]
    closest = [r["closest_after_clear_m"] for r in cleared]
    failed = [r["steps"] for r in rows if r["failed"]]
    summary = {
        "episodes": len(rows),
        "cleared": len(cleared),
        "cleared_at_step_median": statistics.median(r["cleared_at_step"] for r in cleared) if cleared else None,
        "closest_after_clear_m_median": round(statistics.median(closest), 4) if closest else None,
        "came_within_3cm": sum(c <= 0.03 for c in closest),
        "failed": sum(r["failed"] for r in rows),
        "failed_step_median": statistics.median(failed) if failed else None,
        "cover_held_at_end": sum(r["cover_held_at_end"] for r in rows),
        "gripper_opening_end_median": round(float(np.median([r["gripper_opening_end"] for r in rows])), 3),
        "tcp_to_target_end_m_median": round(float(np.median([r["tcp_to_target_end_m"] for r in rows])), 4),
        "success": sum(r["success"] for r in rows),
    }  # fmt: skip
    print(json.dumps(summary, indent=1))
    if args.out:
        command = f"python benchmarks/bench_after_the_cover.py {args.run} --episodes {args.episodes} --out {args.out}"
        doc = {"date": time.strftime("%Y-%m-%d"), "command": command, "run": str(args.run),
               "provenance": provenance(), "summary": summary, "episodes": rows}  # fmt: skip
        args.out.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
