"""What the training reward tells a critic at each stage: the expert's discounted return from there vs holding still.

    python benchmarks/bench_stage_values.py --tasks shell-pick,po-pick-place --episodes 10 --json F.json

Scripted-expert episodes (Franka, default randomisation, evaluation seeds 100000..), the training reward of
``--shaping`` (the env's reward terms). For each stage the expert first reaches and each discount ``gamma``,
the expert's discounted return from that step to the episode's end, against holding still there for the
rest of the episode (the expert's actions replayed to that step, then no motion with the gripper as last
commanded). Each discount gets the trainer's reward weights for it (``training_reward_weights``: the level
terms scale with 1 - gamma). Where the expert's return is below holding still, a critic with that discount
values hovering above going on: a stall that more env steps do not fix. Means over episodes (a stage an
episode never reached is left out).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from kgm3po.envs.registry import make_env
from kgm3po.provenance import provenance
from kgm3po.train.trainer import training_reward_weights

GAMMAS = (0.8, 0.9, 0.95, 0.99)


def discounted(rewards: np.ndarray, gamma: float) -> float:
    return float(np.sum(rewards * gamma ** np.arange(len(rewards))))


def _episode(env, seed: int, actions: list[np.ndarray] | None = None, hold_from: int | None = None):
    """Play the expert (or replay ``actions`` up to ``hold_from`` and then hold still: no motion, the gripper
    as last commanded) from the reset of ``seed``; returns (rewards, actions, first step of each stage)."""
    env.reset(seed=seed)
    expert = env.task.expert()
    expert.reset()
    rewards, taken, stage_at = [], [], {}
    stages = [s.name for s in env.task.stages]
    done = False
    while not done:
        t = len(rewards)
        if actions is None:
            a = np.clip(expert.act(env.sim, env.task), -1.0, 1.0)
        elif t < hold_from:
            a = actions[t]
        else:
            a = np.r_[np.zeros(6), actions[hold_from - 1][6]]
        _, r, term, trunc, info = env.step(a)
        rewards.append(r)
        taken.append(a)
        for k in range(int(info["privileged"]["stage"])):
            stage_at.setdefault(stages[k], len(rewards))  # rewards from this index on come after the stage
        done = term or trunc
    return np.array(rewards), taken, stage_at, bool(info["success"])


def stage_values(task: str, episodes: int, shaping: str) -> dict:
    out: dict = {"by_gamma": {}}
    for gamma in GAMMAS:
        weights = training_reward_weights(gamma, [task], shaping)
        env = make_env(task, "franka", obs_mode="state", reward_weights=weights)
        out["stages"] = [s.name for s in env.task.stages]
        table: dict[str, dict[str, list[float]]] = {}
        successes = 0
        for ep in range(episodes):
            seed = 100_000 + ep
            rewards, actions, stage_at, ok = _episode(env, seed)
            successes += ok
            for name, at in stage_at.items():
                if at >= len(rewards):
                    continue
                held, *_ = _episode(env, seed, actions, hold_from=at)
                row = table.setdefault(name, {"expert": [], "hold": []})
                row["expert"].append(discounted(rewards[at:], gamma))
                row["hold"].append(discounted(held[at:], gamma))
        env.close()
        out["expert_success"] = successes / episodes
        out["by_gamma"][str(gamma)] = {
            name: {
                "weights": weights,
                "expert": round(float(np.mean(v["expert"])), 3),
                "hold": round(float(np.mean(v["hold"])), 3),
                "expert_above_hold": round(float(np.mean(np.array(v["expert"]) > np.array(v["hold"]))), 2),
                "episodes": len(v["expert"]),
            }
            for name, v in table.items()
        }
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="pick-cube,pick-place,open-cabinet,po-pick,po-pick-place,shell-pick")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--shaping", default="levels")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    result = {
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "command": f"python benchmarks/bench_stage_values.py --tasks {args.tasks} --episodes {args.episodes} "
        f"--shaping {args.shaping}",
        "provenance": provenance(),
        "tasks": {},
    }
    for task in args.tasks.split(","):
        res = stage_values(task, args.episodes, args.shaping)
        result["tasks"][task] = res
        print(f"{task} (expert success {res['expert_success']:.2f}): expert return vs holding still, per stage")
        for g, table in res["by_gamma"].items():
            cells = [f"{s} {v['expert']:+.2f}/{v['hold']:+.2f}" for s, v in table.items()]
            print(f"  gamma {g}: " + " · ".join(cells))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
