"""A batched vector env: N envs split across a few worker processes, results in shared memory.

Gymnasium's ``AsyncVectorEnv`` runs one process per env; on a 2-core laptop that means dozens of processes
contending for two cores and one pipe round trip per env per step. Here each worker owns a contiguous
slice of envs and steps them back to back, writing observations straight into shared memory; one
message per worker per step carries the actions in and the rewards / flags / infos out. A worker steps the
scene graphs of its envs (``camera+kg``) in one batched call after their physics and rendering.

Autoreset is Gymnasium's ``SAME_STEP`` mode: when an episode ends, the returned observation is already
the first one of the next episode, and ``infos["final_obs"]`` / ``infos["final_info"]`` (masked by
``infos["_final_obs"]``) hold the last observation and info of the finished one. ``reset(seed=s)``
seeds env i with ``s + i``; later episodes continue each env's own generator, so a seed fixes the whole
batch of trajectories bit for bit, whatever the number of workers. An error raised by an env (a bad
action) is re-raised here with its type and message; reset before stepping on. A reset that raises is
retried with a fresh seed drawn from the env's own generator (so still fixed by the first seed), logged,
and counted in ``infos["reset_failures"]``; only ``MAX_RESET_RETRIES`` failures in a row are re-raised.
A worker that dies is reported as a ``RuntimeError``.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import multiprocessing as mp
import os
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import (
    CloudpickleWrapper,
    batch_space,
    create_shared_memory,
    read_from_shared_memory,
)

from kgm3po.envs.manip_env import ManipulationEnv

EnvFn = Callable[[], gym.Env]
MAX_RESET_RETRIES = 5
"""Failed resets of one env in a row that are retried before the error is re-raised."""
_LOG = logging.getLogger(__name__)


def reset_with_retries(env: gym.Env, seed: int | None, options: dict | None, index: int) -> tuple[Any, dict]:
    """``env.reset``, retried with a fresh seed from the env's generator when it raises; the info counts the
    failures as ``reset_failures``."""
    failures = 0
    while True:
        try:
            obs, info = env.reset(seed=seed, options=options)
        except Exception as exc:
            failures += 1
            if failures > MAX_RESET_RETRIES:
                raise
            seed = int(env.unwrapped.np_random.integers(2**31 - 1))
            _LOG.warning("env %d: reset failed (%s: %s); retrying with seed %d", index, type(exc).__name__, exc, seed)
            continue
        return obs, (dict(info, reset_failures=failures) if failures else info)


def _write_views(views: Any, index: int, value: Any) -> None:
    """Write env ``index``'s observation ``value`` through ``views`` (``read_from_shared_memory``'s arrays over
    the shared memory, made once per worker): Gymnasium's ``write_to_shared_memory`` looks every buffer up
    again on each write, which for the graph's several arrays cost more than the copies."""
    if isinstance(views, dict):
        for key, sub in views.items():
            _write_views(sub, index, value[key])
    elif isinstance(views, tuple):
        for sub, part in zip(views, value, strict=True):
            _write_views(sub, index, part)
    else:
        views[index] = value


class _EnvGroup:
    """The envs of one worker; shared by the in-process and the multi-process paths."""

    def __init__(self, fns: Sequence[EnvFn], offset: int, space: gym.Space, shm: Any, num_envs: int) -> None:
        self.envs = [fn() for fn in fns]
        self.offset, self.space, self.shm = offset, space, shm
        self.batched = [e for e in self.envs if isinstance(e, ManipulationEnv) and e.kg is not None]
        """Envs whose graph updates run as one batch per step (``ManipulationEnv.finish_graph_steps``)."""
        if len(self.batched) != len(self.envs):
            self.batched = []  # a mixed group (other env types) steps each env on its own
        for env in self.batched:
            env.defer_graph = True
        self._views = read_from_shared_memory(space, shm, n=num_envs)
        """The whole batch's arrays over the shared memory, nested as the space (made once)."""

    def _write(self, i: int, obs: Any) -> None:
        _write_views(self._views, self.offset + i, obs)

    def reset(self, seeds: list[int | None], options: dict | None) -> list[dict]:
        infos = []
        for i, (env, seed) in enumerate(zip(self.envs, seeds, strict=True)):
            obs, info = reset_with_retries(env, seed, options, self.offset + i)
            self._write(i, obs)
            infos.append(info)
        return infos

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        n = len(self.envs)
        rew, term, trunc = np.zeros(n), np.zeros(n, bool), np.zeros(n, bool)
        stepped = []
        try:
            for i, env in enumerate(self.envs):
                obs, rew[i], term[i], trunc[i], info = env.step(actions[i])
                stepped.append((obs, info))
        finally:  # every env's graph update at once, before any env resets (those that stepped, if one raised)
            if self.batched:
                ManipulationEnv.finish_graph_steps(self.batched[: len(stepped)], [obs for obs, _ in stepped])
        infos = []
        for i, (env, (obs, info)) in enumerate(zip(self.envs, stepped, strict=True)):
            if term[i] or trunc[i]:
                final_obs, final_info = obs, info
                obs, info = reset_with_retries(env, None, None, self.offset + i)
                info = dict(info, final_obs=final_obs, final_info=final_info)
            self._write(i, obs)
            infos.append(info)
        return rew, term, trunc, infos

    def call(self, name: str, args: tuple, kwargs: dict) -> list[Any]:
        out = []
        for env in self.envs:
            attr = getattr(env.unwrapped, name)
            out.append(attr(*args, **kwargs) if callable(attr) else attr)
        return out

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _worker(pipe: Any, fns: CloudpickleWrapper, offset: int, space: gym.Space, shm: Any, num_envs: int) -> None:
    # llvmpipe's thread count (LP_NUM_THREADS) is set by kgm3po.sim.gl before the worker's first GL context
    group = None
    try:
        group = _EnvGroup(fns.fn, offset, space, shm, num_envs)
        pipe.send(("ok", None))
        while True:
            cmd, payload = pipe.recv()
            if cmd == "close":
                break
            try:
                pipe.send(("ok", getattr(group, cmd)(*payload)))
            except Exception as exc:  # report, keep serving: the env may be reset and used again
                pipe.send(("error", (type(exc).__name__, str(exc), traceback.format_exc())))
    except (KeyboardInterrupt, EOFError):
        pass
    except Exception as exc:
        pipe.send(("error", (type(exc).__name__, str(exc), traceback.format_exc())))
    finally:
        if group is not None:
            group.close()
        pipe.close()


_ERRORS = {"ValueError": ValueError, "RuntimeError": RuntimeError, "TypeError": TypeError}


class BatchedVectorEnv(VectorEnv):
    """``num_envs`` envs over ``num_workers`` processes (0: all in this process)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}  # noqa: RUF012 - Gymnasium's convention

    def __init__(
        self,
        env_fns: Sequence[EnvFn],
        num_workers: int | None = None,
        context: str = "forkserver",
    ) -> None:
        self.num_envs = len(env_fns)
        if self.num_envs < 1:
            raise ValueError("BatchedVectorEnv needs at least one env")
        if num_workers is None:
            num_workers = min(self.num_envs, os.cpu_count() or 1)
        if not 0 <= num_workers <= self.num_envs:
            raise ValueError(f"num_workers must be in 0..{self.num_envs}, got {num_workers}")
        probe = env_fns[0]()
        self.single_observation_space = probe.observation_space
        self.single_action_space = probe.action_space
        self.metadata = dict(self.metadata, render_fps=probe.metadata.get("render_fps", 10))
        probe.close()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        ctx = mp.get_context(context)
        self._shm = create_shared_memory(self.single_observation_space, n=self.num_envs, ctx=ctx)
        self._obs = read_from_shared_memory(self.single_observation_space, self._shm, n=self.num_envs)
        bounds = np.linspace(0, self.num_envs, max(num_workers, 1) + 1).round().astype(int)
        self._slices = [slice(a, b) for a, b in itertools.pairwise(bounds)]
        self._local: _EnvGroup | None = None
        self._pipes: list[Any] = []
        self._procs: list[Any] = []
        self.closed = False
        if num_workers == 0:
            self._local = _EnvGroup(env_fns, 0, self.single_observation_space, self._shm, self.num_envs)
            return
        for sl in self._slices:
            parent, child = ctx.Pipe()
            proc = ctx.Process(
                target=_worker,
                args=(
                    child,
                    CloudpickleWrapper(list(env_fns[sl])),
                    sl.start,
                    self.single_observation_space,
                    self._shm,
                    self.num_envs,
                ),
                daemon=True,
            )
            proc.start()
            child.close()
            self._pipes.append(parent)
            self._procs.append(proc)
        self._gather()

    # ------------------------------------------------------------------ plumbing
    def _gather(self) -> list[Any]:
        results, error = [], None
        for i, pipe in enumerate(self._pipes):
            try:
                status, payload = pipe.recv()
            except (EOFError, ConnectionResetError):
                raise self._died(i) from None
            if status == "error" and error is None:
                error = payload
            results.append(payload)
        if error is not None:
            name, msg, tb = error
            raise _ERRORS.get(name, RuntimeError)(msg if name in _ERRORS else f"{name} in env worker: {msg}\n{tb}")
        return results

    def _died(self, i: int) -> RuntimeError:
        self._procs[i].join(timeout=1)
        return RuntimeError(
            f"env worker {i} died (exit code {self._procs[i].exitcode}); close this vector env and make a new one"
        )

    def _run(self, cmd: str, payloads: list[tuple]) -> list[Any]:
        if self._local is not None:
            return [getattr(self._local, cmd)(*payloads[0])]
        for i, (pipe, payload) in enumerate(zip(self._pipes, payloads, strict=True)):
            try:
                pipe.send((cmd, payload))
            except (BrokenPipeError, ConnectionResetError):
                raise self._died(i) from None
        return self._gather()

    def _combine_infos(self, per_worker: list[list[dict]]) -> dict[str, Any]:
        infos: dict[str, Any] = {}
        for i, info in enumerate(info for group in per_worker for info in group):
            infos = self._add_info(infos, info, i)
        return infos

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict | None = None):
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"got {len(seeds)} seeds for {self.num_envs} envs")
        slices = self._slices if self._local is None else [slice(0, self.num_envs)]
        infos = self._run("reset", [(seeds[sl], options) for sl in slices])
        return self._copy_obs(), self._combine_infos(infos)

    def step(self, actions: np.ndarray):
        actions = np.asarray(actions, dtype=np.float64)
        expected = (self.num_envs, *self.single_action_space.shape)
        if actions.shape != expected:
            raise ValueError(f"actions must have shape {expected}, got {actions.shape}")
        if not np.all(np.isfinite(actions)):
            bad = sorted({int(i) for i in np.argwhere(~np.isfinite(actions))[:, 0]})
            raise ValueError(f"actions contain NaN or inf (envs {bad})")
        slices = self._slices if self._local is None else [slice(0, self.num_envs)]
        results = self._run("step", [(actions[sl],) for sl in slices])
        rew = np.concatenate([r[0] for r in results])
        term = np.concatenate([r[1] for r in results])
        trunc = np.concatenate([r[2] for r in results])
        return self._copy_obs(), rew, term, trunc, self._combine_infos([r[3] for r in results])

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Call a method (or read an attribute) of every env's unwrapped env."""
        slices = self._slices if self._local is None else [slice(0, self.num_envs)]
        out = self._run("call", [(name, args, kwargs) for _ in slices])
        return tuple(x for group in out for x in group)

    def _copy_obs(self) -> dict[str, Any]:
        return _deep_copy(self._obs)

    def close_extras(self, **kwargs: Any) -> None:
        if self._local is not None:
            self._local.close()
        for pipe in self._pipes:
            with contextlib.suppress(BrokenPipeError, OSError):
                pipe.send(("close", None))
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()


def _deep_copy(obs: Any) -> Any:
    """Copy out of the shared buffers, nested dicts (the ``graph`` entry) included."""
    if isinstance(obs, dict):
        return {k: _deep_copy(v) for k, v in obs.items()}
    return obs.copy()


def make_vector_env(
    task: str = "pick-cube", robot: str = "franka", num_envs: int = 4, num_workers: int | None = None, **env_kwargs: Any
) -> BatchedVectorEnv:
    """A batched vector env of one task x robot."""
    from functools import partial

    from kgm3po.envs.registry import make_env

    fns = [partial(make_env, task, robot, **env_kwargs) for _ in range(num_envs)]
    return BatchedVectorEnv(fns, num_workers=num_workers)
