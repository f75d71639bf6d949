"""Which cube a trained policy goes for: the named one, a distractor, or none.

    python benchmarks/probe_which_cube.py RUN_DIR [RUN_DIR ...] --episodes 20 --json F.json

Plays each run's deterministic policy on the evaluation seeds of its cube task (pick-cube, pick-place) and
records, per episode, how close the TCP came to each cube and which cubes it grasped. A policy that reaches a
distractor as often as the named cube has learned the pick but not the goal's colour; one that reaches no
cube has not learned the reach. ``stages.REACH_TOLERANCE`` is the reach radius.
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
from kgm3po.tasks.cubes import CubeTask
from kgm3po.tasks.stages import REACH_TOLERANCE
from kgm3po.train.trainer import load_run


def which_cube(run: Path, episodes: int) -> dict:
    """Shares of episodes whose TCP reached the named cube, only a distractor, or no cube, and grasp counts."""
    cfg, agent = load_run(run)
    env = make_env(cfg.task, cfg.robot, obs_mode=cfg.obs or "camera+kg", **cfg.env_settings)
    task = env.task
    if not isinstance(task, CubeTask):
        raise SystemExit(f"{run}: {cfg.task} is not a cube task (pick-cube, pick-place)")
    closest: list[np.ndarray] = []
    grasped: list[np.ndarray] = []
    orders: list[list[int]] = []  # per episode: the named cube first, then the distractors

    def recorded(e, t: Transition) -> None:
        sim = e.sim
        if t.action is None:
            closest.append(np.full(task.num_cubes, np.inf))
            grasped.append(np.zeros(task.num_cubes, dtype=bool))
            orders.append([task.target] + [i for i in range(task.num_cubes) if i != task.target])
        tcp, _ = sim.tcp_pose()
        for i, body in enumerate(task.cube_bodies):
            closest[-1][i] = min(closest[-1][i], float(np.linalg.norm(tcp - sim.data.xpos[body])))
            grasped[-1][i] |= bool(sim.grasping(task.cube_geom_masks[i]))

    torch.manual_seed(EVAL_SEED)
    play(env, AgentPolicy(agent), [EVAL_SEED + ep for ep in range(episodes)], on_step=recorded)
    near = np.array([c[o] for c, o in zip(closest, orders, strict=True)])
    held = np.array([g[o] for g, o in zip(grasped, orders, strict=True)])
    reached = near <= REACH_TOLERANCE
    return {
        "run": run.name,
        "task": cfg.task,
        "episodes": episodes,
        "cubes": task.num_cubes,
        "reached_named": float(reached[:, 0].mean()),
        "reached_only_a_distractor": float((~reached[:, 0] & reached[:, 1:].any(axis=1)).mean()),
        "reached_none": float((~reached.any(axis=1)).mean()),
        "grasped_named": float(held[:, 0].mean()),
        "grasped_a_distractor": float(held[:, 1:].any(axis=1).mean()),
        "closest_named_m_median": float(np.median(near[:, 0])),
        "closest_distractor_m_median": float(np.median(near[:, 1:].min(axis=1))),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+", help="run directories (newest checkpoint, else policy.pt)")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    out = [which_cube(run, args.episodes) for run in args.runs]
    for r in out:
        print(json.dumps(r))
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
