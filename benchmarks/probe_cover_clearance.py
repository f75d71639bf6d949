"""Cover tasks: does a trained policy take the cover off the cube, or push the two along together?

    python benchmarks/probe_cover_clearance.py RUN_DIR [--episodes 10] [--json FILE]

Plays the run's deterministic policy from the task's own resets (evaluation seeds) and reports, per episode,
the two tests of a cleared cover: the test the tasks used up to commit 868d69c (the cover's centre 6 cm or
more, in xy, from where it came down) and the current one (its rim 1 cm or more outside the target's footprint,
``CoverSpec.clearance``, wherever the cube now is); with the cover-to-cube distance at the step the old test
first held. A policy that pushes cover and cube along together passes the old test and not the current one.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from kgm3po.envs.registry import make_env
from kgm3po.eval.agent import EVAL_SEED, AgentPolicy
from kgm3po.eval.rollouts import Transition, play
from kgm3po.tasks.base import Task
from kgm3po.train.trainer import load_run

OLD_CLEAR_DISTANCE = 0.06
"""The old test's threshold: the cover's centre this far (xy, m) from where it came down."""


def cover_and_start(task: Task) -> tuple[int, np.ndarray]:
    """The target's cover body and where it came down (shell-pick has three covers, po-pick-place one)."""
    if hasattr(task, "cover_bodies"):
        return task.cover_bodies[task.target], task.cover_starts[task.target]
    return task.cover_body, task.cover_start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    cfg, agent = load_run(args.run)
    env = make_env(cfg.task, cfg.robot, obs_mode=cfg.obs, **cfg.env_settings)
    episodes: list[dict] = []

    def on_step(e, t: Transition) -> None:
        task, sim = e.task, e.sim
        if t.action is None:
            episodes.append({"old_cleared_at": None, "gap_then": None, "cleared_at": None, "success": False})
            return
        body, start = cover_and_start(task)
        cover, cube = sim.data.xpos[body], sim.data.xpos[task.target_body]
        ep = episodes[-1]
        if ep["old_cleared_at"] is None and np.linalg.norm(cover[:2] - start[:2]) >= OLD_CLEAR_DISTANCE:
            ep["old_cleared_at"], ep["gap_then"] = t.step, round(float(np.linalg.norm(cover[:2] - cube[:2])), 3)
        if ep["cleared_at"] is None and t.info["privileged"]["cleared"]:
            ep["cleared_at"] = t.step
        ep["success"] = bool(t.info.get("success", False))

    torch.manual_seed(EVAL_SEED)
    play(env, AgentPolicy(agent), [EVAL_SEED + k for k in range(args.episodes)], on_step=on_step)
    old = sum(e["old_cleared_at"] is not None for e in episodes)
    new = sum(e["cleared_at"] is not None for e in episodes)
    gaps = [e["gap_then"] for e in episodes if e["gap_then"] is not None]
    summary = {
        "run": str(args.run),
        "episodes": len(episodes),
        "old_test_cleared": old,
        "clearance_test_cleared": new,
        "median_cover_to_cube_when_old_test_held_m": float(np.median(gaps)) if gaps else None,
        "success": sum(e["success"] for e in episodes),
        "per_episode": episodes,
    }
    print(json.dumps({k: v for k, v in summary.items() if k != "per_episode"}, indent=1))
    print("per episode (old test's step, cover-to-cube xy then, clearance test's step):")
    print([(e["old_cleared_at"], e["gap_then"], e["cleared_at"]) for e in episodes])
    if args.json:
        args.json.write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
