"""Scripted-expert skills: small steps a task's expert chains (move, grasp, release, lift, pull).

Every skill returns an action in [-1, 1]^7 or ``None`` when it is done, and then the expert moves on to
the next. Moves steer the controller's *commanded* pose (privileged), so they never integrate tracking lag.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.geometry import quat_error, quat_mul, quat_yaw, yaw_quat
from kgm3po.sim.scene import DOWN_QUAT

PointFn = Callable[[MujocoBackend], np.ndarray]
YawFn = Callable[[MujocoBackend], float]
OPEN, CLOSED = -1.0, 1.0


def symmetric_yaw(object_yaw: float, current_yaw: float, period: float) -> float:
    """The heading equivalent to ``object_yaw`` under ``period`` symmetry that is closest to ``current_yaw``."""
    return float(object_yaw + np.round((current_yaw - object_yaw) / period) * period)


def body_yaw(body: int, period: float = np.pi / 2, offset: float = 0.0) -> YawFn:
    """Grasp heading aligned with a body (a cube: period pi/2), nearest to the current commanded heading."""
    return lambda sim: symmetric_yaw(
        quat_yaw(sim.data.xquat[body]) + offset, quat_yaw(sim.controller.target_quat), period
    )


def move_action(sim: MujocoBackend, pos: np.ndarray, yaw: float, grip: float) -> np.ndarray:
    """Action that moves the commanded TCP towards ``pos``, pointing down with heading ``yaw``."""
    ctl = sim.controller
    a = np.zeros(7)
    a[:3] = (pos - ctl.target_pos) / ctl.config.max_pos_step
    a[:3] /= max(1.0, float(np.max(np.abs(a[:3]))))  # scale, not clip: keep the straight-line direction
    target_quat = quat_mul(yaw_quat(yaw), DOWN_QUAT)
    a[3:6] = np.clip(quat_error(target_quat, ctl.target_quat) / ctl.config.max_rot_step, -1.0, 1.0)
    a[6] = grip
    return a


class Skill(ABC):
    def start(self, sim: MujocoBackend) -> None:  # noqa: B027 - optional hook
        """Called when the skill becomes active."""

    @abstractmethod
    def act(self, sim: MujocoBackend) -> np.ndarray | None: ...


@dataclass
class MoveTo(Skill):
    """Go to a point (recomputed every step); done within ``tol`` (3-D) of it.

    With ``travel_z``, the move keeps at least that height while far (> 3 cm) from the point in xy: used
    to clear walls, bins and the cabinet on the way.
    """

    point: PointFn
    yaw: YawFn
    grip: float = OPEN
    tol: float = 0.01
    travel_z: float | None = None
    max_steps: int = 30
    _steps: int = field(default=0, init=False)

    def start(self, sim: MujocoBackend) -> None:
        self._steps = 0

    def act(self, sim: MujocoBackend) -> np.ndarray | None:
        goal = np.array(self.point(sim), dtype=float)
        tcp, _ = sim.tcp_pose()
        if np.linalg.norm(tcp - goal) < self.tol or self._steps >= self.max_steps:
            return None
        self._steps += 1
        if self.travel_z is not None and np.linalg.norm((goal - tcp)[:2]) > 0.03:
            goal[2] = max(goal[2], self.travel_z)
        return move_action(sim, goal, self.yaw(sim), self.grip)


@dataclass
class Hold(Skill):
    """Stay at a point with the gripper at ``grip`` for ``steps`` control steps (close or open)."""

    point: PointFn
    yaw: YawFn
    grip: float
    steps: int = 3
    _left: int = field(default=0, init=False)

    def start(self, sim: MujocoBackend) -> None:
        self._left = self.steps

    def act(self, sim: MujocoBackend) -> np.ndarray | None:
        if self._left <= 0:
            return None
        self._left -= 1
        return move_action(sim, np.asarray(self.point(sim), float), self.yaw(sim), self.grip)


@dataclass
class Offset(Skill):
    """Move by a fixed offset from where the TCP was when the skill started (lift, pull); done within ``tol``."""

    delta: PointFn
    yaw: YawFn
    grip: float = CLOSED
    tol: float = 0.01
    max_steps: int = 20
    speed: float = 1.0
    """Fraction of the full-scale action used at most (gentler pulls)."""
    _goal: np.ndarray = field(default_factory=lambda: np.zeros(3), init=False)
    _steps: int = field(default=0, init=False)

    def start(self, sim: MujocoBackend) -> None:
        self._goal = sim.tcp_pose()[0] + np.asarray(self.delta(sim), float)
        self._steps = 0

    def act(self, sim: MujocoBackend) -> np.ndarray | None:
        if np.linalg.norm(sim.tcp_pose()[0] - self._goal) < self.tol or self._steps >= self.max_steps:
            return None
        self._steps += 1
        a = move_action(sim, self._goal, self.yaw(sim), self.grip)
        a[:3] *= min(1.0, self.speed / max(float(np.max(np.abs(a[:3]))), 1e-9))
        return a


def grasp(
    point: PointFn, yaw: YawFn, hover: float = 0.08, travel_z: float | None = None, close_steps: int = 3
) -> list[Skill]:
    """Above the point, down to it, close."""
    above = lambda sim: np.asarray(point(sim)) + np.array([0.0, 0.0, hover])  # noqa: E731
    return [
        MoveTo(above, yaw, OPEN, tol=0.02, travel_z=travel_z),
        MoveTo(point, yaw, OPEN, tol=0.008),
        Hold(point, yaw, CLOSED, steps=close_steps),
    ]


def place(point: PointFn, yaw: YawFn, travel_z: float, open_steps: int = 2) -> list[Skill]:
    """Carry the held object to the point (at least ``travel_z`` high on the way) and let go."""
    return [MoveTo(point, yaw, CLOSED, tol=0.015, travel_z=travel_z), Hold(point, yaw, OPEN, steps=open_steps)]
