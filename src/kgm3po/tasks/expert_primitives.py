"""Building blocks for scripted experts: proportional moves of the TCP in the action space."""

from __future__ import annotations

import numpy as np

from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.geometry import quat_error, quat_mul, yaw_quat
from kgm3po.sim.scene import DOWN_QUAT


def tcp_yaw(quat: np.ndarray) -> float:
    """Heading of the TCP x axis in the world xy plane."""
    w, x, y, z = quat
    return float(np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z)))


def nearest_symmetric_yaw(object_yaw: float, current_yaw: float, period: float = np.pi / 2) -> float:
    """The grasp heading equivalent to ``object_yaw`` under ``period`` symmetry closest to ``current_yaw``."""
    k = np.round((current_yaw - object_yaw) / period)
    return float(object_yaw + k * period)


def move_to(sim: MujocoBackend, pos: np.ndarray, yaw: float, grip: float, gain: float = 1.0) -> np.ndarray:
    """Action that moves the commanded TCP pose towards ``pos``, pointing down with heading ``yaw``.

    It steers the controller's commanded pose (not the measured one), so it never integrates tracking lag.
    """
    ctl = sim.controller
    a = np.zeros(7)
    a[:3] = np.clip(gain * (pos - ctl.target_pos) / ctl.config.max_pos_step, -1.0, 1.0)
    target_quat = quat_mul(yaw_quat(yaw), DOWN_QUAT)
    a[3:6] = np.clip(quat_error(target_quat, ctl.target_quat) / ctl.config.max_rot_step, -1.0, 1.0)
    a[6] = grip
    return a
