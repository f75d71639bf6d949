"""Shell-pick: is the cover held at the `cleared` hand-over, and what a policy does once it clears the cover.

    python benchmarks/probe_cover_handover.py RUN_DIR

Prints, for 12 hand-overs from the ``cleared`` stage on (physics only), the start stage, whether the gripper
holds the target's cover and the TCP's distance to the cube; then, for 10 episodes of the run's deterministic
policy from the task's own resets, the step the cover was cleared, the share of the later steps holding the
cover, and the TCP's final distance to the cube.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from kgm3po.envs.registry import make_env
from kgm3po.eval.agent import EVAL_SEED, AgentPolicy
from kgm3po.train.trainer import load_run


def main() -> None:
    env = make_env("shell-pick", "franka", obs_mode="state")
    env.expert_starts.share, env.expert_starts.first_stage = 1.0, "cleared"
    names = [s.name for s in env.task.stages]
    rows = []
    for s in range(12):
        _, info = env.reset(seed=EVAL_SEED + s)
        q = info["privileged"]
        rows.append((names[int(q["stage"]) - 1], q["cover_grasped"], round(q["tcp_to_target"], 3)))
    print("hand-over (stage, cover_grasped, tcp_to_target):", rows)
    cfg, agent = load_run(Path(sys.argv[1]))
    env = make_env("shell-pick", "franka", obs_mode="camera+kg", **cfg.env_settings)
    policy = AgentPolicy(agent)
    torch.manual_seed(EVAL_SEED)
    out = []
    for ep in range(10):
        obs, info = env.reset(seed=EVAL_SEED + ep)
        policy.reset()
        done, held, cleared_at, t = False, [], None, 0
        while not done:
            obs, _, term, trunc, info = env.step(policy(obs))
            t += 1
            q = info["privileged"]
            if q["cleared"] and cleared_at is None:
                cleared_at = t
            if cleared_at is not None:
                held.append(q["cover_grasped"])
            done = term or trunc
        out.append((cleared_at, float(np.mean(held)) if held else None, round(q["tcp_to_target"], 3)))
    print("own resets (step cleared, share of later steps holding the cover, final tcp_to_target):", out)


if __name__ == "__main__":
    main()
