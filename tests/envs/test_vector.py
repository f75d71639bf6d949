"""The batched vector env: worker processes, autoreset, determinism independent of the worker count."""

from __future__ import annotations

import numpy as np
import pytest

from kgm3po.envs.vector import make_vector_env


def _run(num_workers: int, steps: int = 30, obs_mode: str = "camera"):
    venv = make_vector_env("pick-cube", "franka", num_envs=4, num_workers=num_workers, obs_mode=obs_mode)
    rng = np.random.default_rng(0)
    obs, _ = venv.reset(seed=11)
    trace = [obs]
    rewards, dones, finals = [], [], 0
    for _ in range(steps):
        obs, r, term, trunc, info = venv.step(rng.uniform(-1, 1, (4, 7)))
        trace.append(obs)
        rewards.append(r)
        dones.append(term | trunc)
        if "_final_obs" in info:
            finals += int(info["_final_obs"].sum())
    venv.close()
    return trace, np.array(rewards), np.array(dones), finals


def test_workers_match_inline_bit_for_bit():
    inline = _run(0)
    multi = _run(2)
    np.testing.assert_array_equal(inline[1], multi[1])
    for a, b in zip(inline[0], multi[0], strict=True):
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])


def _graph_run(task: str, batched: bool, steps: int) -> list:
    venv = make_vector_env(task, "franka", num_envs=3, num_workers=0, obs_mode="camera+kg")
    group = venv._local
    assert len(group.batched) == 3
    if not batched:  # each env updates its own graph inside its step, as a lone env does
        for env in group.batched:
            env.defer_graph = False
        group.batched = []
    rng = np.random.default_rng(1)
    obs, _ = venv.reset(seed=5)
    trace = [obs]
    for _ in range(steps):
        obs, _r, _term, _trunc, info = venv.step(rng.uniform(-1, 1, (3, 7)))
        trace.append(obs)
        if "_final_obs" in info:
            trace.append([f["graph"] for f in info["final_obs"][info["_final_obs"]]])
    venv.close()
    return trace


@pytest.mark.parametrize(("task", "steps"), [("pick-cube", 30), ("po-pick-place", 12)])
def test_batched_graph_steps_match_each_env_stepping_its_own(task, steps):
    """A worker's one batched graph update gives the observations (final ones at an autoreset included) that
    each env gives updating its own graph in its step."""
    alone, batched = _graph_run(task, False, steps), _graph_run(task, True, steps)
    assert len(alone) == len(batched)
    for a, b in zip(alone, batched, strict=True):
        if isinstance(a, list):
            for ga, gb in zip(a, b, strict=True):
                for k in ga:
                    np.testing.assert_array_equal(ga[k], gb[k])
            continue
        for k in a:
            if k == "graph":
                for g in a[k]:
                    np.testing.assert_array_equal(a[k][g], b[k][g])
            else:
                np.testing.assert_array_equal(a[k], b[k])


def test_a_batched_step_that_raises_still_updates_the_graphs_of_the_envs_that_stepped():
    """An env raising mid-batch: the envs before it stepped, and their graphs follow as if each had stepped
    alone, so stepping on gives the same observations."""

    def fail_once(env):
        step = env.step

        def failing(action):
            env.step = step
            raise RuntimeError("simulated failure")

        env.step = failing

    traces = []
    for batched in (False, True):
        venv = make_vector_env("pick-cube", "franka", num_envs=3, num_workers=0, obs_mode="camera+kg")
        if not batched:
            for env in venv._local.batched:
                env.defer_graph = False
            venv._local.batched = []
        venv.reset(seed=2)
        fail_once(venv._local.envs[2])
        with pytest.raises(RuntimeError, match="simulated failure"):
            venv.step(np.full((3, 7), 0.3))
        traces.append([venv.step(np.full((3, 7), -0.2))[0]["graph"] for _ in range(3)])
        traces[-1].append({"steps": np.array([env.kg.graph.step for env in venv._local.envs])})
        venv.close()
    assert traces[0][-1]["steps"].tolist() == [4, 4, 3]  # env 2 never took the failed step
    for a, b in zip(*traces, strict=True):
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])


def test_autoreset_same_step():
    trace, _rewards, dones, finals = _run(2, steps=30, obs_mode="state")
    assert trace[0]["state"].shape[0] == 4
    assert dones.sum() >= 4  # horizon 24 < 30 steps: every env finished at least once
    assert finals == dones.sum()


def test_bad_actions_are_rejected():
    venv = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=1, obs_mode="state")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        venv.step(np.full((2, 7), np.nan))
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 7)))
    _obs, r, *_ = venv.step(np.zeros((2, 7)))
    assert r.shape == (2,)
    venv.close()


def test_dead_worker_is_reported():
    venv = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=2, obs_mode="state")
    venv.reset(seed=0)
    venv._procs[1].kill()
    venv._procs[1].join()
    with pytest.raises(RuntimeError, match="env worker 1 died"):
        venv.step(np.zeros((2, 7)))
    venv.close()


def test_nested_observations_are_copied_out_of_shared_memory():
    venv = make_vector_env("pick-cube", "franka", num_envs=2, num_workers=1, obs_mode="camera+kg")
    try:
        first, _ = venv.reset(seed=0)
        kept = first["graph"]["nodes"].copy()
        for _ in range(3):
            venv.step(np.full((2, 7), 0.5))
        np.testing.assert_array_equal(first["graph"]["nodes"], kept)
    finally:
        venv.close()


class _FlakyReset:
    """A pick-cube env whose reset raises on its 2nd and 3rd calls (like a layout that could not be placed)."""

    def __init__(self) -> None:
        from kgm3po.envs.registry import make_env

        self.env = make_env("pick-cube", "franka", obs_mode="state")
        self.calls = 0

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, seed=None, options=None):
        self.calls += 1
        if self.calls in (2, 3):
            self.env.reset(seed=seed, options=options)  # consume the draw, as a failing layout would
            raise RuntimeError("could not place the objects")
        return self.env.reset(seed=seed, options=options)


def _flaky_run(caplog) -> tuple[int, list]:
    from kgm3po.envs.vector import BatchedVectorEnv

    venv = BatchedVectorEnv([_FlakyReset], num_workers=0)
    venv.reset(seed=3)
    failures, trace = 0, []
    with caplog.at_level("WARNING", logger="kgm3po.envs.vector"):
        for _ in range(60):  # horizon 24: the autoreset after the first episode fails twice, then succeeds
            obs, *_, info = venv.step(np.zeros((1, 7)))
            failures += int(np.sum(info.get("reset_failures", 0)))
            trace.append(obs["state"].copy())
    venv.close()
    return failures, trace


def test_a_failing_reset_is_retried_counted_and_logged(caplog):
    failures, trace = _flaky_run(caplog)
    assert failures == 2
    assert sum("reset failed" in r.message for r in caplog.records) == 2
    again, trace2 = _flaky_run(caplog)
    assert again == 2
    np.testing.assert_array_equal(np.array(trace), np.array(trace2))  # the fresh draws are fixed by the seed
