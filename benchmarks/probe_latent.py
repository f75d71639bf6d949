"""Has a trained M3PO / KG-M3PO policy's latent collapsed? Its spread over the states of replayed episodes.

    python benchmarks/probe_latent.py RUN [RUN ...] [--episodes 2] [--json FILE]

Each RUN (a run directory: its newest checkpoint, else ``policy.pt``) plays its task's evaluation seeds
(``EVAL_SEED``...) with its deterministic policy. Over every step of those episodes the probe records the fused
state ``s`` from the observation encoder, the SimNorm latent ``z = h(s, e)`` and the action, and reports the
standard deviation of each across steps (mean over dimensions), and the share of the latent's SimNorm groups
that are one-hot (largest entry above 0.99). A latent whose spread is near 0 maps every state to one point:
the policy then gives one action everywhere. BENCHMARKS.md "Where runs get stuck" reads it.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from kgm3po.envs.registry import make_env
from kgm3po.eval.agent import EVAL_SEED, AgentPolicy
from kgm3po.eval.rollouts import Transition, play
from kgm3po.models import obs_to_torch
from kgm3po.provenance import provenance
from kgm3po.train.trainer import load_run


def spread(run: Path, episodes: int) -> dict:
    cfg, agent = load_run(run)
    model = getattr(agent, "model", None)
    if model is None or not hasattr(model, "h"):
        raise SystemExit(f"{run}: an M3PO or KG-M3PO run is needed, got agent {cfg.agent}")
    env = make_env(cfg.task, cfg.robot, obs_mode=cfg.obs, **replace(cfg, split="train").env_settings)
    states, latents, actions = [], [], []

    def on_step(env, t: Transition) -> None:
        with torch.no_grad():
            obs = obs_to_torch(t.obs, add_batch_dim=True)
            s = model.obs_encoder(obs)
            z, _ = model.encode(obs)
        states.append(s[0].numpy())
        latents.append(z[0].numpy())
        if t.action is not None:
            actions.append(np.asarray(t.action, float))

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(EVAL_SEED)
        play(env, AgentPolicy(agent), [EVAL_SEED + k for k in range(episodes)], on_step=on_step)
    env.close()
    z = np.array(latents)
    groups = z.reshape(len(z), -1, model.h[-1].group)  # SimNorm's groups
    return {
        "run": str(run),
        "task": cfg.task,
        "agent": cfg.agent,
        "steps": len(z),
        "state_std": round(float(np.array(states).std(0).mean()), 5),
        "latent_std": round(float(z.std(0).mean()), 5),
        "latent_groups_one_hot": round(float((groups.max(-1) > 0.99).mean()), 3),
        "action_std": [round(float(x), 4) for x in np.array(actions).std(0)],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    rows = [spread(run, args.episodes) for run in args.runs]
    for r in rows:
        print(json.dumps(r))
    if args.json is not None:
        runs = " ".join(str(r) for r in args.runs)
        doc = {"date": time.strftime("%Y-%m-%d %H:%M"), "provenance": provenance(), "runs": rows,
               "command": f"python benchmarks/probe_latent.py {runs} --episodes {args.episodes}"}  # fmt: skip
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
