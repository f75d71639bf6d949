"""A trained run's policy evaluated from the expert's states past a stage, beside the task's own resets.

    python benchmarks/eval_from_expert_states.py RUN_DIR --first-stage cleared --episodes 20 --json F.json

Every evaluation reset plays the scripted expert to a stage drawn from ``--first-stage`` on (the
``cleared-starts`` curriculum's hand-over, ``ManipulationEnv._expert_start``) and the deterministic policy
takes over there; the same seeds are then played from the task's own resets. Where the first succeeds and the
second does not, the policy can finish the task but not reach the states it was handed. ``--by-start-stage``
instead plays the hand-overs one by one and groups them by the stage the episode started at: how far each got
and how many succeeded; ``--within-stage N`` spreads the hand-overs at ``--first-stage`` up to N further expert
steps into it (the ``cleared-spread-starts`` curriculum), and on the cover tasks the grouping then tells the
starts with the expert still holding the cover from those after it let go.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from kgm3po.envs.registry import make_env
from kgm3po.eval.agent import EVAL_SEED, AgentPolicy, evaluate_agent
from kgm3po.eval.rollouts import Transition, play
from kgm3po.train.trainer import load_run


def by_start_stage(agent, env, episodes: int) -> dict:
    """Hand-over episodes grouped by their start stage: n, each episode's furthest stage, the success rate (an
    episode succeeded if the task's success held at any step)."""
    names = [s.name for s in env.task.stages]
    starts: list[str] = []
    success: list[float] = []

    def on_step(_, t: Transition) -> None:
        q = t.info["privileged"]
        if t.action is None:
            stage = int(q["stage"])
            name = names[stage - 1] if stage else "none"
            if "cover_grasped" in q and name == env.expert_starts.first_stage and env.expert_starts.within_stage:
                name += " (holding the cover)" if q["cover_grasped"] > 0 else " (cover let go)"
            starts.append(name)
            success.append(0.0)
        success[-1] = max(success[-1], float(q["success"]))

    torch.manual_seed(EVAL_SEED)
    stats = play(env, AgentPolicy(agent), [EVAL_SEED + ep for ep in range(episodes)], on_step=on_step)
    found = defaultdict(list)
    for start, furthest, ok in zip(starts, stats.stages, success, strict=True):
        found[start].append((furthest, ok))
    return {
        k: {
            "n": len(v),
            "furthest": [names[f - 1] if f else "none" for f, _ in v],
            "success": float(np.mean([s for _, s in v])),
        }
        for k, v in found.items()
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="a run directory (its newest checkpoint, else its policy.pt)")
    p.add_argument("--first-stage", default="cleared", help="the earliest stage the expert hands over at")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--by-start-stage", action="store_true", help="group the hand-overs by their start stage")
    p.add_argument("--within-stage", type=int, default=0, help="spread the first stage's hand-overs this far in")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    cfg, agent = load_run(args.run)
    obs = cfg.obs or "camera+kg"
    handed = make_env(cfg.task, cfg.robot, obs_mode=obs, **cfg.env_settings)
    names = [s.name for s in handed.task.stages]
    if args.first_stage not in names[:-1]:
        raise SystemExit(f"--first-stage {args.first_stage!r}: {cfg.task} has stages {', '.join(names[:-1])}")
    handed.expert_starts.share, handed.expert_starts.first_stage = 1.0, args.first_stage
    handed.expert_starts.within_stage = args.within_stage
    if args.by_start_stage:
        grouped = by_start_stage(agent, handed, args.episodes)
        print(args.run.name, json.dumps(grouped))
        if args.json is not None:
            args.json.write_text(json.dumps({"run": args.run.name, "by_start_stage": grouped}, indent=1) + "\n")
        return
    own = make_env(cfg.task, cfg.robot, obs_mode=obs, **cfg.env_settings)
    out = {
        "run": args.run.name,
        "first_stage": args.first_stage,
        "within_stage": args.within_stage,
        "from_expert_states": evaluate_agent(agent, cfg.task, cfg.robot, args.episodes, obs, env=handed),
        "own_resets": evaluate_agent(agent, cfg.task, cfg.robot, args.episodes, obs, env=own),
    }
    for k in ("from_expert_states", "own_resets"):
        r = out[k]
        print(f"{k:18s} success {r['success_rate']:.2f}  score {r['normalized_score']:.0f}  stages {r['stages']}")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
