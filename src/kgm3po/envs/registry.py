"""Env ids ``kgm3po/<Task>-<Robot>-v0`` and the task x robot factory."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from kgm3po.sim.robots import ROBOTS, check_robot
from kgm3po.tasks import TASKS, task_class

ROBOT_NAMES = {"franka": "Franka", "ur5e": "UR5e"}
ENTRY_POINT = "kgm3po.envs.manip_env:ManipulationEnv"


def env_id(task: str, robot: str) -> str:
    return f"kgm3po/{task_class(task).env_name}-{ROBOT_NAMES[check_robot(robot)]}-v0"


def env_ids() -> list[str]:
    return [env_id(t, r) for t in TASKS for r in ROBOTS]


def register_all() -> None:
    """Register every task x robot combination with Gymnasium (idempotent)."""
    for task in TASKS:
        for robot in ROBOTS:
            eid = env_id(task, robot)
            if eid not in gym.registry:
                gym.register(
                    id=eid, entry_point=ENTRY_POINT, kwargs={"task": task, "robot": robot}, disable_env_checker=True
                )


def make_env(task: str = "pick-cube", robot: str = "franka", **kwargs: Any) -> gym.Env:
    """Build an env directly (no Gymnasium wrappers)."""
    from kgm3po.envs.manip_env import ManipulationEnv

    return ManipulationEnv(task=task, robot=robot, **kwargs)
