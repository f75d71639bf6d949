"""Experience collection for the trainer: a collector hands the agent's actions to envs and returns rollouts.

``VectorCollector`` steps the trainer's batched vector env (every agent but IMPALA); the Ray collector of
``ray_collect.py`` gathers rollouts from Ray actors. Both return ``(Rollout, finished episodes)`` where each
finished episode is ``(return, success)``.
"""

from __future__ import annotations

import time
from functools import partial
from typing import Any

import numpy as np

from kgm3po.agents.rollout import Rollout
from kgm3po.envs.registry import make_env
from kgm3po.envs.vector import BatchedVectorEnv
from kgm3po.models import obs_to_torch


class CollectorError(RuntimeError):
    """Collection failed (e.g. an IMPALA actor died); the message is one line naming what failed."""


Episode = tuple[float, float]
"""(return, success) of one finished episode."""


def env_fns(cfg: Any, num_envs: int, offset: int = 0) -> list:
    """Constructors of ``num_envs`` training envs of a ``TrainConfig`` (tasks interleaved: env ``offset + i``
    gets task ``(offset + i) % len(tasks)``; obs regime, randomisation, curriculum and reward weights)."""
    tasks = cfg.tasks
    return [
        partial(
            make_env,
            tasks[(offset + i) % len(tasks)],
            cfg.robot,
            obs_mode=cfg.obs,
            curriculum=cfg.curriculum,
            reward_weights=cfg.reward_weights,
            **cfg.env_settings,
        )
        for i in range(num_envs)
    ]


class RolloutStepper:
    """Steps a vector env with an agent for T steps into a rollout, tracking episode returns; used by the
    trainer's collector and by each IMPALA actor."""

    def __init__(self, venv: BatchedVectorEnv, seed: int) -> None:
        self.venv = venv
        self.obs, _ = venv.reset(seed=seed)
        self.ep_return = np.zeros(venv.num_envs)
        self.ep_terms: dict[str, np.ndarray] = {}
        """Per-env running sums of each weighted reward term of the current episode."""
        self.term_sums: list[dict[str, float]] = []
        """Per-term sums of the episodes finished in the latest ``run`` (what the reward was made of)."""
        self.ro: Rollout | None = None
        self.act_s = 0.0
        """Seconds in ``agent.act`` since the start (planning included)."""
        self.plan_s = 0.0
        """Seconds of that the agent spent planning (its ``plan_s``)."""
        self.unroll_s = 0.0
        """Seconds in ``run`` since the start."""
        self.reset_failures = 0
        """Resets that raised and were retried with a fresh draw (``BatchedVectorEnv``), since the start."""

    def run(self, agent: Any, T: int, rng: np.random.Generator) -> tuple[Rollout, list[Episode]]:
        if self.ro is None or self.ro.T != T:
            self.ro = Rollout(T, self.obs, self.venv.single_action_space.shape[0])
        ro, episodes = self.ro, []
        t_run, plan0 = time.perf_counter(), getattr(agent, "plan_s", 0.0)
        self.term_sums = []
        ro.clear()
        ended = getattr(agent, "episodes_ended", None)  # per-env state between steps (``agents.base``)
        for _ in range(T):
            t0 = time.perf_counter()
            action, extras = agent.act(obs_to_torch(self.obs), rng=rng)
            self.act_s += time.perf_counter() - t0
            nxt, reward, term, trunc, info = self.venv.step(action)
            ro.add(self.obs, action, extras, reward, term, trunc, nxt, info.get("final_obs"), info.get("_final_obs"))
            self.ep_return += reward
            done = term | trunc
            if ended is not None and done.any():
                ended(done)
            self._add_terms(info, done)
            if "reset_failures" in info:
                self.reset_failures += int(np.sum(info["reset_failures"]))
            for i in np.flatnonzero(done):
                episodes.append((float(self.ep_return[i]), float(info["final_info"]["success"][i])))
                self.ep_return[i] = 0.0
                self.term_sums.append({k: float(v[i]) for k, v in self.ep_terms.items()})
                for v in self.ep_terms.values():
                    v[i] = 0.0
            self.obs = nxt
        self.unroll_s += time.perf_counter() - t_run
        self.plan_s += getattr(agent, "plan_s", 0.0) - plan0
        return ro, episodes

    def _add_terms(self, info: dict, done: np.ndarray) -> None:
        """Add this step's reward terms (a finished episode's last step: from its ``final_info``)."""
        terms = info.get("reward_terms") or {}
        final = (info.get("final_info") or {}).get("reward_terms") or {}
        for name in set(terms) | set(final):
            if name.startswith("_"):
                continue
            value = np.where(done, final.get(name, 0.0), terms.get(name, 0.0)) if final else terms[name]
            total = self.ep_terms.setdefault(name, np.zeros(self.venv.num_envs))
            total += np.nan_to_num(np.asarray(value, float))


class VectorCollector:
    """The trainer's own vector env (``num_envs`` envs over ``workers`` processes)."""

    def __init__(self, cfg: Any, seed: int) -> None:
        self.venv = BatchedVectorEnv(env_fns(cfg, cfg.num_envs), num_workers=cfg.workers)
        self.stepper = RolloutStepper(self.venv, seed)
        self.observation_space = self.venv.single_observation_space
        self.action_dim = self.venv.single_action_space.shape[0]

    @property
    def act_s(self) -> float:
        return self.stepper.act_s

    @property
    def plan_s(self) -> float:
        return self.stepper.plan_s

    @property
    def env_s(self) -> float:
        """Seconds of collection besides acting: stepping the envs, mostly."""
        return max(self.stepper.unroll_s - self.stepper.act_s, 0.0)

    @property
    def term_sums(self) -> list[dict[str, float]]:
        return self.stepper.term_sums

    @property
    def reset_failures(self) -> int:
        return self.stepper.reset_failures

    def collect(self, agent: Any, rng: np.random.Generator) -> tuple[Rollout, list[Episode]]:
        return self.stepper.run(agent, agent.cfg.rollout, rng)

    def set_progress(self, step: int) -> None:
        """Drive every env's curriculum from the trainer's env-step count."""
        self.venv.call("set_progress", step)

    def close(self) -> None:
        self.venv.close()
