"""Episode rollouts of scripted and random policies (used by the CLI, calibration and tests)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from kgm3po.envs.manip_env import ManipulationEnv
from kgm3po.envs.registry import env_id, make_env
from kgm3po.settings import unknown

POLICIES = ("expert", "random")


@dataclass
class RolloutSummary:
    """What ``kgm3po expert`` / ``kgm3po random`` print as JSON."""

    env_id: str
    policy: str
    episodes: int
    seed: int
    success_rate: float
    mean_return: float
    std_return: float
    mean_length: float
    returns: list[float]
    successes: list[bool]

    def to_dict(self, with_episodes: bool = False) -> dict:
        d = asdict(self)
        if not with_episodes:
            d.pop("returns")
            d.pop("successes")
        return d


def policy_fn(env: ManipulationEnv, policy: str, seed: int) -> tuple[Callable[[], np.ndarray], Callable[[], None]]:
    """(act, on_reset) callables of a named policy."""
    if policy == "expert":
        expert = env.task.expert()
        return (lambda: expert.act(env.sim, env.task)), expert.reset
    if policy == "random":
        rng = np.random.default_rng(seed)
        return (lambda: rng.uniform(-1.0, 1.0, 7)), (lambda: None)
    raise unknown("policy", policy, POLICIES, "policies")


@dataclass
class Transition:
    """What ``play`` shows ``on_step``: the observation after the reset (``action`` None) or after a step."""

    episode: int
    step: int
    obs: dict[str, Any]
    action: np.ndarray | None
    reward: float
    info: dict[str, Any]
    done: bool = False
    """The episode ended with this step (no action follows this observation)."""


StepHook = Callable[[ManipulationEnv, Transition], None]


@dataclass
class EpisodeStats:
    """Per-episode results of ``play``."""

    returns: list[float]
    successes: list[bool]
    lengths: list[int]
    stages: list[int]
    """The furthest ``stage_index`` each episode reached (``kgm3po.tasks.stages``)."""
    failures: list[bool]
    """Whether each episode ended by the task's failure (an object off the table), not by success or time."""


def play(
    env: ManipulationEnv,
    act: Callable[[dict], np.ndarray],
    seeds: list[int],
    on_reset: Callable[[], None] = lambda: None,
    on_step: StepHook | None = None,
    frames: list[np.ndarray] | None = None,
    bar: Any = None,
) -> EpisodeStats:
    """The one episode loop: reset with each seed, ``act(obs)`` until the episode ends. ``on_step`` sees the
    env after the reset and after every step; ``frames`` collects ``env.render()`` before every step of
    the first episode; ``bar`` (tqdm) shows the running success. A policy with a ``reset()`` method (a
    planner keeping its previous plan) is told of every new episode."""
    stats = EpisodeStats([], [], [], [], [])
    policy_reset = getattr(act, "reset", None)
    for k, seed in enumerate(seeds):
        obs, info = env.reset(seed=seed)
        on_reset()
        if policy_reset is not None:
            policy_reset()
        if on_step:
            on_step(env, Transition(k, 0, obs, None, 0.0, info))
        furthest = int(info["privileged"]["stage"])
        total, steps, info = 0.0, 0, {"success": False}
        while True:
            if frames is not None and k == 0:
                frames.append(env.render())
            action = act(obs)
            obs, r, term, trunc, info = env.step(action)
            total += float(r)
            steps += 1
            furthest = max(furthest, int(info["privileged"]["stage"]))
            if on_step:
                on_step(env, Transition(k, steps, obs, action, float(r), info, bool(term or trunc)))
            if term or trunc:
                break
        stats.returns.append(total)
        stats.successes.append(bool(info.get("success", False)))
        stats.lengths.append(steps)
        stats.stages.append(furthest)
        stats.failures.append(bool(info.get("privileged", {}).get("failure", 0.0)))
        if bar is not None:
            bar.update(1)
            bar.set_postfix(success=f"{np.mean(stats.successes):.2f}", refresh=False)
    return stats


def run_episodes(
    task: str,
    robot: str,
    policy: str,
    episodes: int,
    seed: int = 0,
    progress: bool = False,
    env: ManipulationEnv | None = None,
    on_step: StepHook | None = None,
    **env_kwargs,
) -> RolloutSummary:
    """Roll out ``episodes`` episodes (episode k is reset with seed ``seed + k``)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    own = env is None
    env = env or make_env(task, robot, obs_mode=env_kwargs.pop("obs_mode", "state"), **env_kwargs)
    act, on_reset = policy_fn(env, policy, seed)
    bar = tqdm(total=episodes, desc=f"{policy} {env_id(task, robot)}", disable=not progress, unit="ep")
    stats = play(env, lambda obs: act(), [seed + k for k in range(episodes)], on_reset, on_step, bar=bar)
    bar.close()
    returns, successes, lengths = stats.returns, stats.successes, stats.lengths
    if own:
        env.close()
    return RolloutSummary(
        env_id=env_id(task, robot),
        policy=policy,
        episodes=episodes,
        seed=seed,
        success_rate=float(np.mean(successes)),
        mean_return=float(np.mean(returns)),
        std_return=float(np.std(returns)),
        mean_length=float(np.mean(lengths)),
        returns=returns,
        successes=successes,
    )
