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
from kgm3po.eval.rollouts import Transition, play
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
    episodes: list[dict] = []

    def on_step(_, t: Transition) -> None:
        q = t.info["privileged"]
        if t.action is None:
            episodes.append({"cleared_at": None, "held": []})
            return
        e = episodes[-1]
        if q["cleared"] and e["cleared_at"] is None:
            e["cleared_at"] = t.step
        if e["cleared_at"] is not None:
            e["held"].append(q["cover_grasped"])
        e["final"] = round(q["tcp_to_target"], 3)

    torch.manual_seed(EVAL_SEED)
    play(env, AgentPolicy(agent), [EVAL_SEED + ep for ep in range(10)], on_step=on_step)
    out = [(e["cleared_at"], float(np.mean(e["held"])) if e["held"] else None, e["final"]) for e in episodes]
    print("own resets (step cleared, share of later steps holding the cover, final tcp_to_target):", out)


if __name__ == "__main__":
    main()
