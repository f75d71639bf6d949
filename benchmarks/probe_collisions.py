"""Where a trained policy's arm touches obstacles: the steps the `collision` reward term charges, and what was hit.

    python benchmarks/probe_collisions.py RUN [RUN ...] --episodes 5 --json benchmarks/results/learning-diagnosis/F.json

Each run's newest checkpoint (else its ``policy.pt``) plays its deterministic policy from the evaluation seeds,
on the task's own resets. At every step where ``MujocoBackend.arm_collision`` holds (the term pays −0.5 then),
the (robot body, obstacle geom) pairs in contact are counted. The scripted expert is played on the same seeds
for comparison. BENCHMARKS.md, "Where runs get stuck", reads the figures.
"""

from __future__ import annotations

import argparse
import collections
import json
from pathlib import Path

import mujoco
import torch

from kgm3po.envs.registry import make_env
from kgm3po.eval.agent import EVAL_SEED, AgentPolicy
from kgm3po.eval.rollouts import Transition, play, policy_fn
from kgm3po.sim.backend import MujocoBackend
from kgm3po.train.run_dir import write_json
from kgm3po.train.trainer import load_run


def _pairs(sim: MujocoBackend) -> set[tuple[str, str]]:
    """(robot body, obstacle geom) pairs in contact now (the scene's own robot and obstacle geom lists)."""
    m, d = sim.model, sim.data
    robot, obstacle = set(sim.scene.robot_geoms.tolist()), set(sim.scene.obstacle_geoms.tolist())
    found = set()
    for c in d.contact[: d.ncon]:
        for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            if a in robot and b in obstacle:
                body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[a])
                geom = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, b)
                other = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[b])
                found.add((body, geom or f"a geom of {other}"))
    return found


def probe(env, act, episodes: int, on_reset=lambda: None) -> dict:
    """Collision steps per episode and the pairs hit, over ``episodes`` evaluation seeds."""
    sim = env.unwrapped.sim
    hits: collections.Counter = collections.Counter()
    steps = touching = 0

    def on_step(_, t: Transition) -> None:
        nonlocal steps, touching
        if t.action is None:
            return
        steps += 1
        if sim.arm_collision():
            touching += 1
            hits.update(_pairs(sim))

    torch.manual_seed(EVAL_SEED)
    play(env, act, [EVAL_SEED + ep for ep in range(episodes)], on_reset=on_reset, on_step=on_step)
    return {
        "episodes": episodes,
        "steps": steps,
        "collision_steps": touching,
        "collision_steps_per_episode": touching / episodes,
        "pairs": [{"robot": r, "obstacle": o, "steps": n} for (r, o), n in hits.most_common()],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    out: dict = {"command": "python benchmarks/probe_collisions.py " + " ".join(map(str, args.runs))
                 + f" --episodes {args.episodes}", "runs": {}, "expert": {}}  # fmt: skip
    for run in args.runs:
        cfg, agent = load_run(run)
        env = make_env(cfg.task, cfg.robot, obs_mode=cfg.obs or "camera+kg", **cfg.env_settings)
        out["runs"][str(run)] = {"task": cfg.task, **probe(env, AgentPolicy(agent), args.episodes)}
        if cfg.task not in out["expert"]:
            act, on_reset = policy_fn(env.unwrapped, "expert", EVAL_SEED)
            out["expert"][cfg.task] = probe(env, lambda _obs, act=act: act(), args.episodes, on_reset)
        env.close()
    print(json.dumps(out, indent=1))
    if args.json:
        write_json(args.json, out)


if __name__ == "__main__":
    main()
