"""Where pick-place stalls at the release: the gripper command that lets the cube go, and a run's command there.

    python benchmarks/probe_release.py [RUN_DIR ...] --episodes 20 --json F.json

From the scripted expert's first step over the bin (the ``carry-starts`` hand-over, ``--task`` pick-place or
po-pick-place), every gripper command of a sweep is held for up to three steps with the arm still: which
commands let go of the cube (``grasped`` falls) and which put it in the bin (success). For each M3PO or
KG-M3PO run given, its deterministic policy plays the same hand-overs; at every step with the cube over the
bin the probe records the gripper entry's Gaussian (mean, standard deviation) and the chance that a sampled
command falls below the release threshold, the way training explores. With ``--planner`` the run's MPPI
planner (its own world model, value and planner settings, as during collection) acts instead in the same
hand-overs: does the learned model, searched, find the release the policy does not? A second sweep caps the
gripper command along the expert's own carry, from the lift to the bin: does carrying need a command near +1?
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kgm3po.agents.planner import mppi
from kgm3po.envs.registry import make_env
from kgm3po.eval.agent import EVAL_SEED, AgentPolicy
from kgm3po.eval.rollouts import Transition, play
from kgm3po.models import obs_to_torch
from kgm3po.tasks.stages import LIFT_CLEARANCE
from kgm3po.train.trainer import load_run

COMMANDS = (1.0, 0.6, 0.2, 0.1, 0.0, -0.1, -0.2, -0.4, -0.6, -1.0)
"""The gripper commands swept (-1 open ... +1 closed)."""


def handed_env(task: str, robot: str, obs_mode: str, **settings):
    """An env whose every reset is the expert's first step over the bin."""
    env = make_env(task, robot, obs_mode=obs_mode, **settings)
    env.expert_starts.share, env.expert_starts.first_stage = 1.0, "over_bin"
    return env


def sweep(task: str, robot: str, episodes: int) -> dict:
    """Per command: the share of hand-overs that let go within three steps, and the share that succeeded."""
    env = handed_env(task, robot, "state")
    out = {}
    for c in COMMANDS:
        let_go, ok = [], []
        for ep in range(episodes):
            env.reset(seed=EVAL_SEED + ep)
            action = np.zeros(7)
            action[-1] = c
            released = succeeded = False
            for _ in range(3):
                _, _, terminated, truncated, info = env.step(action)
                q = info["privileged"]
                released |= q["grasped"] == 0.0
                succeeded |= q["success"] > 0.0
                if terminated or truncated:
                    break
            let_go.append(released)
            ok.append(succeeded)
        out[f"{c:+.1f}"] = {"let_go": float(np.mean(let_go)), "success": float(np.mean(ok))}
    return out


def carry_sweep(task: str, robot: str, episodes: int) -> dict:
    """For each command from +1 down to 0 (all above the release threshold): the scripted expert's carry from the
    task's own resets with the gripper entry capped at that command from the lift on; how many lifted cubes
    reach the bin's footprint still held and how many are dropped on the way."""
    env = make_env(task, robot, obs_mode="state")
    out = {}
    for c in (1.0, 0.6, 0.3, 0.1, 0.0):
        lifted = carried = dropped = 0
        for ep in range(episodes):
            env.reset(seed=EVAL_SEED + ep)
            expert, held = env.task.expert(), False
            for _ in range(env.horizon):
                action = np.clip(expert.act(env.sim, env.task), -1.0, 1.0)
                if held and action[-1] > 0:
                    action[-1] = min(action[-1], c)
                _, _, terminated, truncated, info = env.step(action)
                q = info["privileged"]
                if not held and q["grasped"] and q["target_height"] > LIFT_CLEARANCE:
                    held, lifted = True, lifted + 1
                if held and q["over_bin"]:
                    carried += 1
                    break
                if held and not q["grasped"]:
                    dropped += 1
                    break
                if terminated or truncated:
                    break
        out[f"{c:+.1f}"] = {"lifted": lifted, "carried_over_bin": carried, "dropped": dropped}
    return out


def threshold(swept: dict) -> float:
    """Halfway between the lowest command that held in most hand-overs and the highest that let go in most."""
    held = [float(c) for c, r in swept.items() if r["let_go"] < 0.5]
    freed = [float(c) for c, r in swept.items() if r["let_go"] >= 0.5]
    if not held or not freed:
        raise SystemExit(f"no release threshold in the sweep: {swept}")
    return (min(held) + max(freed)) / 2


def hand_over_log() -> tuple[list[bool], list[bool], list[bool], Callable[[Any, Transition], None]]:
    """(over the bin per state an action is asked for, let go over the bin per episode, success per episode,
    the ``play`` callback that fills them)."""
    over: list[bool] = []
    released: list[bool] = []
    succeeded: list[bool] = []

    def on_step(_: Any, t: Transition) -> None:
        q = t.info["privileged"]
        if t.action is None:
            released.append(False)
            succeeded.append(False)
        else:
            released[-1] |= q["grasped"] == 0.0 and q["above_bin"] > 0.0
            succeeded[-1] |= q["success"] > 0.0
        if not t.done:  # the policy is asked for an action in this state next
            over.append(q["over_bin"] > 0.0)

    return over, released, succeeded, on_step


def policy_at_the_bin(run: Path, episodes: int, thr: float) -> dict:
    """The run's gripper Gaussian at the steps its deterministic policy holds the cube over the bin."""
    cfg, agent = load_run(run)
    model = getattr(agent, "model", None)
    if model is None or not hasattr(model, "policy"):
        raise SystemExit(f"{run}: {cfg.agent} has no Gaussian policy head; this probe reads M3PO and KG-M3PO runs")
    env = handed_env(cfg.task, cfg.robot, cfg.obs or "camera+kg", **cfg.env_settings)
    heads: list[tuple[float, float]] = []
    policy = model.policy

    def recorded(z, e):
        mean, log_std = policy(z, e)
        std = log_std.exp().expand_as(mean)
        heads.append((float(mean[0, -1]), float(std[0, -1])))
        return mean, log_std

    model.policy = recorded
    over, released, succeeded, on_step = hand_over_log()
    torch.manual_seed(EVAL_SEED)
    play(env, AgentPolicy(agent), [EVAL_SEED + ep for ep in range(episodes)], on_step=on_step)
    model.policy = policy
    if len(heads) != len(over):
        raise SystemExit(f"{run}: {len(heads)} policy calls for {len(over)} states")
    at_bin = [h for h, o in zip(heads, over, strict=True) if o]
    means = np.array([m for m, _ in at_bin])
    stds = np.array([s for _, s in at_bin])
    p = np.array([0.5 * (1 + math.erf((thr - m) / (s * math.sqrt(2)))) for m, s in at_bin])
    return {
        "run": run.name,
        "episodes": episodes,
        "steps_over_bin": len(at_bin),
        "gripper_mean_median": float(np.median(means)) if len(at_bin) else None,
        "gripper_mean_min": float(means.min()) if len(at_bin) else None,
        "gripper_std_median": float(np.median(stds)) if len(at_bin) else None,
        "sampled_release_chance_per_step": float(p.mean()) if len(at_bin) else None,
        "released_over_bin": float(np.mean(released)),
        "success": float(np.mean(succeeded)),
    }


def planner_at_the_bin(run: Path, episodes: int, thr: float) -> dict:
    """The run's MPPI planner acting at every step of the hand-overs, each plan from scratch with the run's
    planner settings, as in collection; the gripper commands it gives over the bin and what they do."""
    cfg, agent = load_run(run)
    model = getattr(agent, "model", None)
    if model is None or not hasattr(agent.cfg, "plan") or getattr(model, "memory", None) is not None:
        raise SystemExit(f"{run}: --planner reads memoryless M3PO and KG-M3PO runs")
    env = handed_env(cfg.task, cfg.robot, cfg.obs or "camera+kg", **cfg.env_settings)
    grip: list[float] = []

    def planned(obs: dict) -> np.ndarray:
        with torch.no_grad():
            z, e = model.encode(obs_to_torch(obs, add_batch_dim=True))
            a = mppi(model, z, e, agent.cfg.plan, agent.cfg.gamma)[0]
        grip.append(float(a[0, -1]))
        return a[0].numpy().astype(np.float64)

    over, released, succeeded, on_step = hand_over_log()
    torch.manual_seed(EVAL_SEED)
    play(env, planned, [EVAL_SEED + ep for ep in range(episodes)], on_step=on_step)
    at_bin = np.array([g for g, o in zip(grip, over, strict=True) if o])
    return {
        "run": run.name,
        "actor": "planner",
        "episodes": episodes,
        "steps_over_bin": len(at_bin),
        "gripper_command_median": float(np.median(at_bin)) if len(at_bin) else None,
        "gripper_command_min": float(at_bin.min()) if len(at_bin) else None,
        "commands_below_threshold": float((at_bin < thr).mean()) if len(at_bin) else None,
        "released_over_bin": float(np.mean(released)),
        "success": float(np.mean(succeeded)),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="*", help="M3PO or KG-M3PO runs (newest checkpoint, else policy.pt)")
    p.add_argument("--task", default="pick-place", choices=("pick-place", "po-pick-place"))
    p.add_argument("--robot", default="franka")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--sweep-episodes", type=int, default=10)
    p.add_argument("--planner", action="store_true", help="also let each run's MPPI planner act in the hand-overs")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    swept = sweep(args.task, args.robot, args.sweep_episodes)
    thr = threshold(swept)
    for c, r in swept.items():
        print(f"command {c}: let go {r['let_go']:.2f}  success {r['success']:.2f}")
    print(f"release threshold {thr:+.2f}")
    carried = carry_sweep(args.task, args.robot, args.sweep_episodes)
    for c, r in carried.items():
        print(f"carry at command {c}: {r}")
    runs = [policy_at_the_bin(run, args.episodes, thr) for run in args.runs]
    if args.planner:
        runs += [planner_at_the_bin(run, args.episodes, thr) for run in args.runs]
    for r in runs:
        print(json.dumps(r))
    if args.json is not None:
        out = {"task": args.task, "robot": args.robot, "sweep": swept, "threshold": thr, "carry": carried, "runs": runs}
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
