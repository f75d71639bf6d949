"""When does a trained policy first have the hidden target in its wrist view? (a diagnostic, not a test)

    python benchmarks/target_in_view.py runs/RUN [--episodes 50]

Replays the run's newest checkpoint with the deterministic policy on the evaluation seeds of its (first) task
and renders the wrist camera's instance mask before every action: the target counts as seen from the first
step with at least ``min_pixels`` (4) of its pixels in view, as the perception counts an object seen. Prints
success, the share of episodes in which the target came into view, the median step it did, and the mean
length of successful episodes. On the PO tasks this tells how much of the episode the occluder actually
hides for a given policy.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from kgm3po.envs.registry import make_env
from kgm3po.knowledge.perception import PerceptionConfig
from kgm3po.models import obs_to_torch
from kgm3po.train.evaluate import EVAL_SEED
from kgm3po.train.trainer import load_run

MIN_PIXELS = PerceptionConfig().min_pixels


def first_seen(run: Path, episodes: int) -> dict:
    cfg, agent = load_run(run)
    env = make_env(cfg.tasks[0], cfg.robot, obs_mode=cfg.obs, randomisation=cfg.randomisation)
    seen_at, success, lengths = [], [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + ep)
        target = env.sim.scene.instance_id(env.task.cube_names[env.task.target])
        seen, done, steps, info = -1, False, 0, {}
        while not done:
            mask = env.sim.render("wrist", rgb=False, segmentation=True).segmentation
            if seen < 0 and np.count_nonzero(mask == target) >= MIN_PIXELS:
                seen = steps
            with torch.no_grad():
                action, _ = agent.act(obs_to_torch(obs, add_batch_dim=True), deterministic=True)
            obs, _, term, trunc, info = env.step(action[0])
            steps, done = steps + 1, bool(term or trunc)
        seen_at.append(seen)
        success.append(bool(info.get("success", False)))
        lengths.append(steps)
    env.close()
    at, ok = np.array(seen_at), np.array(success)
    return {
        "run": str(run),
        "task": cfg.tasks[0],
        "episodes": episodes,
        "success_rate": float(ok.mean()),
        "target_seen_share": float((at >= 0).mean()),
        "first_seen_step_median": float(np.median(at[at >= 0])) if (at >= 0).any() else None,
        "mean_length_of_successes": float(np.mean(np.array(lengths)[ok])) if ok.any() else None,
        "first_seen_step": seen_at,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--episodes", type=int, default=50)
    args = ap.parse_args()
    print(json.dumps(first_seen(args.run, args.episodes)))


if __name__ == "__main__":
    main()
