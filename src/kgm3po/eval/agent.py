"""Evaluation of a trained agent: deterministic policy, fixed seeds, success / return / normalised score."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import numpy as np
import torch

from kgm3po.envs.registry import env_id, make_env
from kgm3po.eval.calibration import normalized_score
from kgm3po.eval.rollouts import play
from kgm3po.models import obs_to_torch
from kgm3po.tasks.stages import stage_shares

EVAL_SEED = 100_000
"""Evaluation episodes use seeds EVAL_SEED + i, disjoint from training's."""


class AgentPolicy:
    """A trained agent as an episode policy: ``policy(obs)`` gives its deterministic action for one env and
    keeps the agent's value estimate of that observation in ``value`` (None where the agent has none)."""

    def __init__(self, agent: Any) -> None:
        self.agent = agent
        self.value: float | None = None

    def __call__(self, obs: dict) -> np.ndarray:
        with torch.no_grad():
            action, extras = self.agent.act(obs_to_torch(obs, add_batch_dim=True), deterministic=True)
        value = extras.get("value") if isinstance(extras, dict) else None
        self.value = float(value.reshape(-1)[0]) if value is not None else None
        return action[0]

    def reset(self) -> None:
        """A new episode starts: agents that carry per-env state between steps (TD-MPC2's warm-started
        plans, through ``episodes_ended``) forget it."""
        ended = getattr(self.agent, "episodes_ended", None)
        if ended is not None:
            ended(np.ones(1, dtype=bool))


def evaluate_agent(
    agent: Any,
    task: str,
    robot: str,
    episodes: int,
    obs_mode: str,
    env_kwargs: dict[str, Any] | None = None,
    video: Path | None = None,
    env: Any = None,
) -> dict[str, Any]:
    """Run ``episodes`` episodes with the deterministic policy; optionally record the first as an MP4. Besides
    success, return and score, ``stages`` gives the share of episodes that reached each of the task's stages and
    ``failure_rate`` the share that ended by the task's failure (an object off the table)."""
    own = env is None
    env = env or make_env(task, robot, obs_mode=obs_mode, **(env_kwargs or {}))
    frames: list[np.ndarray] | None = [] if video is not None else None

    # the deterministic policy may still draw (DreamerV3's latent sample, TD-MPC2's planner samples): a fixed torch
    # seed makes an evaluation repeatable, and forking leaves the caller's (training's) stream as it was
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(EVAL_SEED)
        stats = play(env, AgentPolicy(agent), [EVAL_SEED + ep for ep in range(episodes)], frames=frames)
    returns, successes, lengths = stats.returns, stats.successes, stats.lengths
    if video is not None and frames:
        video.parent.mkdir(parents=True, exist_ok=True)
        tmp = video.with_name(video.stem + ".tmp.mp4")
        imageio.mimwrite(tmp, frames, fps=env.metadata["render_fps"], macro_block_size=1)
        tmp.replace(video)
    eid = env_id(task, robot)
    mean_return = float(np.mean(returns))
    out = {
        "env_id": eid,
        "episodes": episodes,
        "success_rate": float(np.mean(successes)),
        "mean_return": mean_return,
        "std_return": float(np.std(returns)),
        "mean_length": float(np.mean(lengths)),
        "normalized_score": float(normalized_score(eid, mean_return)),
        "stages": stage_shares(env.task.stages, stats.stages),
        "failure_rate": float(np.mean(stats.failures)),
    }
    if own:
        env.close()
    return out
