"""Collectors whose Ray actors step their own envs with copies of the policy while the learner updates.

Two uses: IMPALA's actors (``actors`` / ``batch`` from its config, envs stepped inside each actor) and the
overlapped collection of PPO and M3PO (``--overlap``: one actor whose envs run in their own worker
processes, as the trainer's vector env does), in the style of Sample Factory's double-buffered sampling.

``RayCollector(cfg, seed)`` uses Ray if this process has already initialised it; otherwise it joins the
cluster at ``cfg.ray_address`` or, without one, starts a new local Ray instance (``num_cpus`` = the machine's
cores, no dashboard, a 256 MB object store; ``RAY_ADDRESS`` is not consulted). It then creates ``actors`` Ray
actors. Actor ``i`` builds ``k = num_envs / actors`` envs in its own process (env indices ``i*k .. i*k + k-1``,
so the tasks of ``--task all`` interleave exactly as in the trainer's vector env) over ``workers`` env worker
processes (0: in the actor's process) and its own agent from ``cfg.agent`` / ``cfg.agent_config``, and seeds
torch, numpy and its envs with ``seed + 1000 * i``. The envs' curriculum follows the trainer's step count
(``set_progress``), sent with each unroll. On a cluster every node needs kgm3po installed in the same
environment.

``collect`` ships the learner's weights (``agent.policy_state()``, one ``ray.put``) and launches an unroll on
every actor on its first call; afterwards it waits for ``batch`` finished unrolls, relaunches those actors at
once with the learner's current weights, and returns the unrolls concatenated along the env axis. The actors
thus keep stepping while the learner updates, and their unrolls come from weights one update (or more, with
``batch < actors``) behind: the policy lag V-trace corrects for, and that PPO's ratio against the stored
log-probabilities of the acting weights absorbs. With ``batch == actors`` the order of every call is fixed,
so a seed fixes the run.

Resume: the trainer restores the learner from its checkpoint and builds a fresh collector, whose actors start
new episodes with the restored weights (nothing of an actor is checkpointed; the unrolls in flight are lost).
``close`` kills the actors and, if this collector called ``ray.init``, ``ray.shutdown`` (which stops a local
instance and only disconnects from a cluster); a Ray that was already initialised is left alone. Idempotent.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from typing import Any

import numpy as np
import ray
import torch

from kgm3po.agents.rollout import Rollout, concat
from kgm3po.train.collect import CollectorError, Episode, RolloutStepper, env_fns

OBJECT_STORE_BYTES = 256 * 1024**2
"""Object store of a local Ray instance: a batch of weights and a few unrolls at a time."""
ACTOR_SEED_STRIDE = 1000
NORMAL_PRIORITY = {"env_vars": {"RAY_worker_niceness": "0"}}
"""The runtime env of our actors and tasks: Ray starts its worker processes at niceness 15, so an actor (and
the env workers it starts) would yield the cores to the learner and to any other job."""


class _Actor:
    """One actor (a Ray actor class once wrapped by ``ray.remote`` in ``RayCollector``)."""

    def __init__(self, cfg: Any, index: int, num_envs: int, seed: int, workers: int | None = 0) -> None:
        from kgm3po.agents import make_agent
        from kgm3po.envs.vector import BatchedVectorEnv

        torch.set_num_threads(1)
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        fns = env_fns(cfg, num_envs, offset=index * num_envs)
        self.venv = BatchedVectorEnv(fns, num_workers=workers)
        action_dim = self.venv.single_action_space.shape[0]
        self.agent = make_agent(
            cfg.agent, self.venv.single_observation_space, action_dim, cfg.task_slots, config=cfg.agent_settings
        )
        self.stepper = RolloutStepper(self.venv, seed)

    def spaces(self) -> tuple[Any, int]:
        """(observation space, action dimension) of this actor's envs (the trainer builds the agent from them)."""
        return self.venv.single_observation_space, self.venv.single_action_space.shape[0]

    def unroll(
        self, policy_state: dict[str, Any], step: int
    ) -> tuple[Rollout, list[Episode], dict[str, float], list[dict[str, float]], int]:
        """One unroll of ``rollout`` steps with the given weights, the envs' curriculum at the trainer's env-step
        count ``step``: (rollout, finished episodes, its seconds ``{"unroll", "act", "plan"}``, each finished
        episode's reward-term sums, failed resets so far)."""
        t0 = time.perf_counter()
        self.agent.load_policy_state(policy_state)
        self.venv.call("set_progress", step)
        act0, plan0 = self.stepper.act_s, getattr(self.agent, "plan_s", 0.0)
        ro, episodes = self.stepper.run(self.agent, self.agent.cfg.rollout, self.rng)
        seconds = {
            "unroll": time.perf_counter() - t0,
            "act": self.stepper.act_s - act0,
            "plan": getattr(self.agent, "plan_s", 0.0) - plan0,
        }
        return ro, episodes, seconds, self.stepper.term_sums, self.stepper.reset_failures


def _one_line(exc: BaseException) -> str:
    cause = getattr(exc, "cause", None)
    err = cause if isinstance(cause, BaseException) else exc
    lines = [s.strip() for s in str(err).splitlines() if s.strip()]
    return f"{type(err).__name__}: {lines[0] if lines else 'no message'}"


class RayCollector:
    """``actors`` Ray actors with ``num_envs / actors`` envs each over ``workers`` env processes; see the module
    docstring. ``actors`` and ``batch`` default to the agent config's (IMPALA)."""

    def __init__(
        self, cfg: Any, seed: int, actors: int | None = None, batch: int | None = None, workers: int | None = 0
    ) -> None:
        acfg = cfg.agent_settings
        self.actors_n: int = actors or acfg.actors
        self.batch: int = batch or acfg.batch
        self.label = "IMPALA actor" if actors is None else "collection actor"
        """How errors name an actor."""
        if cfg.num_envs % self.actors_n:
            raise ValueError(
                f"--num-envs {cfg.num_envs} must be divisible by actors={self.actors_n} "
                "(the envs are split evenly over the actors)"
            )
        self.envs_per_actor = cfg.num_envs // self.actors_n
        self._actors: list[Any] = []
        self._pending: dict[Any, int] = {}
        self._seconds = {"unroll": 0.0, "act": 0.0, "plan": 0.0}
        self.term_sums: list[dict[str, float]] = []
        self._reset_failures: dict[int, int] = {}
        """Reward-term sums of the episodes the last ``collect`` returned, in the same order."""
        self._step = 0
        self._closed = False
        self._failed = ""
        self._started_ray = False
        try:
            if not ray.is_initialized():
                if cfg.ray_address:
                    ray.init(address=cfg.ray_address, logging_level=logging.WARNING, log_to_driver=False)
                else:  # "local": a new instance even if another one runs on this machine
                    ray.init(
                        address="local",
                        num_cpus=os.cpu_count() or 1,
                        include_dashboard=False,
                        object_store_memory=OBJECT_STORE_BYTES,
                        logging_level=logging.WARNING,
                        log_to_driver=False,
                    )
                self._started_ray = True  # shut down in close: stops a local instance, disconnects from a cluster
            cpus = float(ray.cluster_resources().get("CPU", 1.0))
            remote = ray.remote(num_cpus=min(1.0, cpus / self.actors_n), max_restarts=0, runtime_env=NORMAL_PRIORITY)(
                _Actor
            )
            self._actors = [
                remote.remote(cfg, i, self.envs_per_actor, seed + ACTOR_SEED_STRIDE * i, workers)
                for i in range(self.actors_n)
            ]
            try:
                self.observation_space, self.action_dim = ray.get(self._actors[0].spaces.remote())
            except ray.exceptions.RayError as exc:
                raise CollectorError(f"{self.label} 0 of {self.actors_n} failed to start: {_one_line(exc)}") from None
        except BaseException:
            self.close()
            raise

    @property
    def act_s(self) -> float:
        """Seconds the actors spent in ``agent.act`` (planning included), summed over their finished unrolls."""
        return self._seconds["act"]

    @property
    def plan_s(self) -> float:
        """Seconds of that spent planning (M3PO's planner phase)."""
        return self._seconds["plan"]

    @property
    def env_s(self) -> float:
        """Seconds the actors spent on their unrolls besides acting: stepping the envs, mostly."""
        return max(self._seconds["unroll"] - self._seconds["act"], 0.0)

    @property
    def reset_failures(self) -> int:
        """Failed (and retried) env resets in all actors, as of each actor's latest unroll."""
        return sum(self._reset_failures.values())

    def set_progress(self, step: int) -> None:
        """The trainer's env-step count, for the curriculum of the envs of the unrolls launched from now on."""
        self._step = step

    def _launch(self, agent: Any, which: list[int], step: int) -> None:
        weights = ray.put(agent.policy_state())
        for i in which:
            self._pending[self._actors[i].unroll.remote(weights, step)] = i

    def collect(self, agent: Any, rng: np.random.Generator) -> tuple[Rollout, list[Episode]]:
        """``learner_batch`` unrolls side by side (ordered by actor) and their finished episodes."""
        if self._closed:
            raise CollectorError("RayCollector is closed")
        if self._failed:
            raise CollectorError(self._failed)
        stale = bool(self._pending)  # launched during the last update, with the weights before it
        if not self._pending:
            self._launch(agent, list(range(self.actors_n)), self._step)
        ready, _ = ray.wait(list(self._pending), num_returns=self.batch)
        results: dict[int, tuple[Rollout, list[Episode], dict[str, float], list[dict[str, float]], int]] = {}
        for ref in ready:
            i = self._pending.pop(ref)
            try:
                results[i] = ray.get(ref)
            except ray.exceptions.RayError as exc:
                self._failed = f"{self.label} {i} of {self.actors_n} failed: {_one_line(exc)}"
                raise CollectorError(self._failed) from None
        order = sorted(results)
        ro = concat([results[i][0] for i in order])
        ro.stale = stale
        self._launch(agent, order, self._step + ro.T * ro.N)  # they run while the trainer counts and updates
        for i in order:
            for k, v in results[i][2].items():
                self._seconds[k] += v
        self.term_sums = [t for i in order for t in results[i][3]]
        self._reset_failures.update({i: results[i][4] for i in order})
        return ro, [ep for i in order for ep in results[i][1]]

    def close(self) -> None:
        """Kill the actors and shut down the Ray this collector initialised (idempotent)."""
        if self._closed:
            return
        self._closed = True
        actors, self._actors = self._actors, []
        self._pending.clear()
        try:
            for a in actors:
                with contextlib.suppress(Exception):  # an actor that already died, or Ray already down
                    ray.kill(a)
        finally:
            if self._started_ray and ray.is_initialized():
                ray.shutdown()
