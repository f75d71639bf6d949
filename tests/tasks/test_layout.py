"""Layouts: regions checked when a task is built, resets that cannot fail on a valid region."""

from __future__ import annotations

import numpy as np
import pytest

from kgm3po.envs.registry import make_env
from kgm3po.tasks import TASK_ORDER
from kgm3po.tasks.layout import LayoutRegion, packing

# po-pick-place seeds whose first greedy draw used to be blocked by its own first placements
ONCE_BLOCKED = (339, 490, 851, 1487)


def _pairwise_clear(xy: np.ndarray, radii: tuple[float, ...]) -> bool:
    return all(
        np.linalg.norm(xy[i] - xy[j]) >= radii[i] + radii[j] - 1e-9
        for i in range(len(radii))
        for j in range(i + 1, len(radii))
    )


@pytest.mark.parametrize("robot", ["franka", "ur5e"])
def test_once_blocked_seeds_reset(robot):
    env = make_env("po-pick-place", robot, obs_mode="state")
    (region,) = env.unwrapped.task.layout_regions()
    for seed in ONCE_BLOCKED:
        env.reset(seed=seed)
        first, _ = env.reset(seed=seed)
        again, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(first["state"], again["state"])  # the seed still fixes the episode
    rng = np.random.default_rng(ONCE_BLOCKED[0])
    xy = region.sample(rng)
    assert _pairwise_clear(xy, region.radii)
    env.close()


def test_tight_region_falls_back_to_the_checked_packing():
    # four discs of radius 0.05 in a 0.2 x 0.2 square: the only layouts are (near) the four corners,
    # which uniform rejection essentially never draws
    region = LayoutRegion.of("tight", [0.05] * 4, np.array([0.0, 0.0]), np.array([0.1, 0.1]))
    region.check("test")
    for seed in range(3):
        xy = region.sample(np.random.default_rng(seed), tries=200, restarts=2)
        assert _pairwise_clear(xy, region.radii)
        assert np.all(xy >= 0.0) and np.all(xy <= 0.1 + 1e-9)


def test_forbidden_box_keeps_the_first_object_out():
    region = LayoutRegion.of(
        "held out",
        [0.03, 0.03],
        np.array([0.0, 0.0]),
        np.array([0.3, 0.3]),
        (np.array([0.0, 0.0]), np.array([0.25, 0.3])),
    )
    fallback = packing(region)
    assert fallback is not None and fallback[0][0] > 0.25
    for seed in range(20):
        assert region.sample(np.random.default_rng(seed))[0][0] > 0.25


def test_impossible_region_is_refused_with_the_task_and_region_named():
    region = LayoutRegion.of("cubes and bin", [0.1] * 5, np.array([0.0, 0.0]), np.array([0.1, 0.1]))
    with pytest.raises(ValueError, match=r"pick-cube: layout region 'cubes and bin' .* cannot hold 5 objects"):
        region.check("pick-cube")


def test_a_task_config_too_tight_fails_at_construction():
    from kgm3po.tasks.cubes import CubeTaskConfig

    with pytest.raises(ValueError, match="pick-cube: layout region 'cubes'"):
        make_env("pick-cube", "franka", obs_mode="state", task_config=CubeTaskConfig(cube_clearance=0.2))


@pytest.mark.parametrize("split", ["train", "novel"])
def test_every_task_region_is_feasible(split):
    for task in TASK_ORDER:
        env = make_env(task, "franka", obs_mode="state", split=split)
        for region in env.unwrapped.task.layout_regions():
            assert packing(region) is not None, (task, split, region.name)
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("split", ["train", "novel"])
@pytest.mark.parametrize("robot", ["franka", "ur5e"])
@pytest.mark.parametrize("task", TASK_ORDER)
def test_ten_thousand_resets(task, robot, split):
    env = make_env(task, robot, obs_mode="state", split=split)
    for seed in range(10_000):
        env.reset(seed=seed)
    env.close()
