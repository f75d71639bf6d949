"""The Gymnasium env: API conformance, determinism, bad actions, observation layout."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import kgm3po  # noqa: F401 - registers the env ids
from kgm3po.envs import env_ids, make_env
from kgm3po.envs.manip_env import PROPRIO_DIM
from kgm3po.tasks import TASKS

IDS = env_ids()
TASK_ROBOTS = [(t, r) for t in TASKS for r in ("franka", "ur5e")]


def test_ten_env_ids_registered():
    assert len(IDS) == 12
    for task in ("PickCube", "PickPlace", "OpenCabinet", "POPick", "POPickPlace"):
        for robot in ("Franka", "UR5e"):
            assert f"kgm3po/{task}-{robot}-v0" in gym.registry


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("eid", IDS)
def test_check_env(eid):
    env = gym.make(eid)
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def _rollout(env, seed: int, steps: int = 24):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    frames, rewards = [obs], []
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 7))
        frames.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return frames, rewards


@pytest.mark.parametrize("task,robot", TASK_ROBOTS)
def test_same_seed_gives_bit_identical_episode(task, robot):
    a, b = make_env(task, robot), make_env(task, robot)  # camera obs, default randomisation
    fa, ra = _rollout(a, 7)
    _rollout(b, 3)  # a different episode first: no state may leak into the next one
    fb, rb = _rollout(b, 7)
    assert ra == rb
    assert len(fa) == len(fb)
    for oa, ob in zip(fa, fb, strict=True):
        for k in oa:
            assert np.array_equal(oa[k], ob[k]), k
    fc, _ = _rollout(a, 8)
    assert not np.array_equal(fa[0]["rgb"], fc[0]["rgb"])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises_and_env_recovers(camera_env, bad):
    env = camera_env
    env.reset(seed=0)
    action = np.zeros(7)
    action[2] = bad
    with pytest.raises(ValueError, match="action"):
        env.step(action)
    obs, _ = env.reset(seed=0)
    obs, r, _term, _trunc, _info = env.step(np.zeros(7))
    assert np.isfinite(r) and env.observation_space.contains(obs)


def test_wrong_action_shape(camera_env):
    camera_env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        camera_env.step(np.zeros(6))


def test_out_of_range_action_is_clipped(camera_env):
    camera_env.reset(seed=0)
    _, r, *_ = camera_env.step(np.full(7, 5.0))
    assert np.isfinite(r)


def test_observation_layout(camera_env):
    obs, info = camera_env.reset(seed=1)
    assert obs["rgb"].shape == (3, 64, 64) and obs["rgb"].dtype == np.uint8
    assert obs["proprio"].shape == (PROPRIO_DIM,)
    assert obs["goal"].shape == (384,) and abs(np.linalg.norm(obs["goal"]) - 1.0) < 1e-4
    assert obs["task_id"].tolist() == [1, 0, 0, 0, 0, 0]
    assert info["goal"].endswith("cube") or "cube" in info["goal"]
    assert camera_env.task.colours[camera_env.task.target] in info["goal"]


def test_reward_terms_in_info_sum_to_reward(camera_env):
    camera_env.reset(seed=2)
    _, r, _, _, info = camera_env.step(np.r_[0.2, 0.1, -0.5, 0, 0, 0.1, 0.0])
    terms = info["reward_terms"]
    assert set(terms) == {
        "success",
        "potential",
        "proximity",
        "holding",
        "staged",
        "events",
        "milestones",
        "release",
        "action",
        "joint_motion",
        "collision",
        "failure",
        "time",
    }
    assert r == pytest.approx(sum(terms.values()))
    assert terms["time"] < 0 and terms["action"] < 0


def test_horizon_truncates():
    env = make_env("pick-cube", "franka", obs_mode="state")
    env.reset(seed=0)
    for t in range(env.horizon):
        _, _, term, trunc, _ = env.step(np.r_[0, 0, 0.5, 0, 0, 0, -1])  # move up and away: never succeeds
        assert not term
        assert trunc == (t == env.horizon - 1)


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="valid tasks: pick-cube, pick-place, open-cabinet, po-pick, po-pick-place"):
        make_env("stack-cubes", "franka")
    with pytest.raises(ValueError, match="valid obs modes: camera, state"):
        make_env("pick-cube", "franka", obs_mode="depth")
    with pytest.raises(ValueError, match="valid render modes: fast, full"):
        make_env("pick-cube", "franka", render_quality="ultra")


def test_reward_weights_override_the_task_weights():
    env = make_env("pick-cube", "franka", obs_mode="state", reward_weights={"time": -1.0, "collision": 0.0})
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(7))
    assert info["reward_terms"]["time"] == -1.0 and info["reward_terms"]["collision"] == 0.0
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    with pytest.raises(ValueError, match="unknown reward term 'colision'"):
        make_env("pick-cube", "franka", obs_mode="state", reward_weights={"colision": 0.0})
