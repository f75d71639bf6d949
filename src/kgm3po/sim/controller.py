"""Delta end-effector control through damped-least-squares differential IK ("whole-body controller").

The 7-d action is ``[dx, dy, dz, rx, ry, rz, grip]`` in [-1, 1]: a TCP displacement (scaled to at most
``max_pos_step`` metres per axis), an axis-angle rotation in the world frame (at most ``max_rot_step``
radians), and a gripper command (-1 open ... +1 closed). The controller keeps a commanded TCP pose that
each action moves; zero action holds it. DLS IK turns the commanded pose into joint-position targets for
the arm's position servos, clipped to the joint limits; a redundant arm also gets a null-space pull
towards its home posture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from kgm3po.sim.geometry import axis_angle_to_quat, mat_to_quat, quat_error, quat_mul, quat_to_mat
from kgm3po.sim.scene import Scene

TRANSLATION, ROTATION, GRIPPER = slice(0, 3), slice(3, 6), 6
"""Entries of the 7-d action: TCP displacement, TCP rotation, gripper command."""
MOTION = slice(TRANSLATION.start, ROTATION.stop)
"""The TCP-motion entries (everything but the gripper's absolute command)."""


@dataclass(frozen=True)
class ControllerConfig:
    """Differential-IK controller settings."""

    max_pos_step: float = 0.05
    """TCP displacement of a full-scale action, per axis (m)."""
    max_rot_step: float = 0.25
    """Rotation of a full-scale action (rad)."""
    max_tilt: float = 0.26
    """Largest angle (rad, ~15°) between the commanded approach axis (TCP z) and the one at reset: rotations
    beyond it are taken back to the cone's edge, as the position is kept in the workspace box. No expert tilts
    (0° on every task and robot); without a limit, exploration noise on rx / ry accumulates in the commanded
    orientation and untrained policies end up with hands tilted 30-60° that cannot grasp. ``inf`` disables."""
    damping: float = 0.05
    """DLS damping lambda."""
    iterations: int = 1
    """IK iterations per control step (warm-started from the last targets, so one suffices at 10 Hz)."""
    null_space_gain: float = 0.3
    """Pull towards the home posture in the Jacobian's null space (redundant arms only)."""
    max_lead: float = 0.1
    """The commanded position may lead the measured TCP by at most this much (no wind-up when blocked)."""
    workspace_low: tuple[float, float, float] = (0.15, -0.45, 0.0)
    """Lower corner of the box the commanded TCP position is kept in (robot base frame)."""
    workspace_high: tuple[float, float, float] = (0.85, 0.45, 0.6)
    """Upper corner of that box."""
    limit_margin: float = 0.02
    """Joint targets stay this far (rad) inside the joint limits."""


class DiffIKController:
    """Maps delta-EE actions to actuator controls for one scene."""

    def __init__(self, scene: Scene, config: ControllerConfig | None = None) -> None:
        self.config = config or ControllerConfig()
        self.model = scene.model
        robot = scene.robot
        m = self.model
        self.site = m.site(robot.tcp_site).id
        joints = [m.joint(n) for n in robot.arm_joints]
        self.qadr = np.array([j.qposadr[0] for j in joints])
        self.dadr = np.array([j.dofadr[0] for j in joints])
        low = np.array([j.range[0] for j in joints]) + self.config.limit_margin
        high = np.array([j.range[1] for j in joints]) - self.config.limit_margin
        self.q_low, self.q_high = low, high
        self.arm_act = np.array([m.actuator(n).id for n in robot.arm_actuators])
        self.grip_act = np.array([m.actuator(n).id for n in robot.gripper_actuators])
        self.grip_open = np.array(robot.gripper_ctrl_open)
        self.grip_closed = np.array(robot.gripper_ctrl_closed)
        self.null_space = robot.null_space
        self.q_home = scene.home_qpos[self.qadr].copy()
        self._scratch = mujoco.MjData(m)
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._jac = np.zeros((6, len(joints)))
        self._err = np.zeros(6)
        self._eye = np.eye(len(joints))
        self._ws_low = np.array(self.config.workspace_low)
        self._ws_high = np.array(self.config.workspace_high)
        self.target_pos = np.zeros(3)
        self.target_quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.home_axis = np.array([0.0, 0.0, -1.0])

    # ------------------------------------------------------------------ state
    def tcp_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Measured TCP position and quaternion."""
        return data.site_xpos[self.site].copy(), mat_to_quat(data.site_xmat[self.site])

    def reset(self, data: mujoco.MjData) -> None:
        """Anchor the commanded pose at the measured one; its approach axis is the tilt cone's centre."""
        self.target_pos, self.target_quat = self.tcp_pose(data)
        self.home_axis = quat_to_mat(self.target_quat)[:, 2].copy()

    # ------------------------------------------------------------------ control
    def command(self, data: mujoco.MjData, action: np.ndarray) -> np.ndarray:
        """Move the commanded pose by ``action``, solve IK, write and return ``data.ctrl``."""
        cfg = self.config
        pos = data.site_xpos[self.site]
        target = self.target_pos + action[TRANSLATION] * cfg.max_pos_step
        lead = target - pos
        dist = np.linalg.norm(lead)
        if dist > cfg.max_lead:
            target = pos + lead * (cfg.max_lead / dist)
        self.target_pos = np.clip(target, self._ws_low, self._ws_high)
        rot = action[ROTATION] * cfg.max_rot_step
        if np.any(rot):
            quat = quat_mul(axis_angle_to_quat(rot), self.target_quat)
            self.target_quat = self._limit_tilt(quat / np.linalg.norm(quat))
        # Warm start from the previous joint targets: they already solve the previous commanded pose.
        q = self.solve(data.qpos, self.target_pos, self.target_quat, cfg.iterations, q_start=data.ctrl[self.arm_act])
        data.ctrl[self.arm_act] = q
        grip = (float(action[GRIPPER]) + 1.0) * 0.5
        data.ctrl[self.grip_act] = self.grip_open + grip * (self.grip_closed - self.grip_open)
        return data.ctrl

    def _limit_tilt(self, quat: np.ndarray) -> np.ndarray:
        """``quat`` rotated back (about the axis normal to both approach axes) into the tilt cone."""
        axis = quat_to_mat(quat)[:, 2]
        tilt = math.acos(min(1.0, max(-1.0, float(axis @ self.home_axis))))
        excess = tilt - self.config.max_tilt
        if excess <= 0:
            return quat
        (ax, ay, az), (hx, hy, hz) = axis, self.home_axis  # per-step hot path: np.cross costs ~0.1 ms
        normal = np.array([ay * hz - az * hy, az * hx - ax * hz, ax * hy - ay * hx])
        norm = math.sqrt(float(normal @ normal))
        if norm < 1e-9:
            return quat
        back = quat_mul(axis_angle_to_quat(normal / norm * excess), quat)
        return back / np.linalg.norm(back)

    def solve(
        self, qpos: np.ndarray, pos: np.ndarray, quat: np.ndarray, iterations: int, q_start: np.ndarray | None = None
    ) -> np.ndarray:
        """Arm joint positions that bring the TCP towards (pos, quat), starting from ``q_start`` (default: the
        arm joints of ``qpos``); the other joints (gripper, objects) are taken from ``qpos``."""
        cfg = self.config
        m, d = self.model, self._scratch
        d.qpos[:] = qpos
        q = (qpos[self.qadr] if q_start is None else q_start).copy()
        d.qpos[self.qadr] = q
        jac, err, lam2 = self._jac, self._err, cfg.damping**2
        for _ in range(iterations):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err[:3] = pos - d.site_xpos[self.site]
            err[3:] = quat_error(quat, mat_to_quat(d.site_xmat[self.site]))
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self.site)
            jac[:3] = self._jacp[:, self.dadr]
            jac[3:] = self._jacr[:, self.dadr]
            jjt = jac @ jac.T
            jjt.flat[::7] += lam2
            dq = jac.T @ np.linalg.solve(jjt, err)
            if self.null_space:
                # (I - J^+ J) projects the posture pull into the (damped) null space of the task
                proj = self._eye - jac.T @ np.linalg.solve(jjt, jac)
                dq += proj @ (cfg.null_space_gain * (self.q_home - q))
            q = np.clip(q + dq, self.q_low, self.q_high)
            d.qpos[self.qadr] = q
        return q


def solve_home_qpos(scene: Scene, tcp_pos: np.ndarray, tcp_quat: np.ndarray, iterations: int = 200) -> np.ndarray:
    """Full ``qpos`` with the arm at the given TCP pose (IK from the robot's seed posture), gripper open."""
    model = scene.model
    qpos = model.qpos0.copy()
    ctl = DiffIKController(scene)
    qpos[ctl.qadr] = np.clip(scene.robot.home_qpos, ctl.q_low, ctl.q_high)
    ctl.q_home = qpos[ctl.qadr].copy()
    target = np.asarray(tcp_pos, float), np.asarray(tcp_quat, float)
    qpos[ctl.qadr] = ctl.solve(qpos, *target, iterations)
    ctl.null_space = False  # finish without the posture bias so the pose is met exactly
    qpos[ctl.qadr] = ctl.solve(qpos, *target, 50)
    d = ctl._scratch
    mujoco.mj_kinematics(model, d)
    err = np.linalg.norm(d.site_xpos[ctl.site] - tcp_pos)
    if err > 1e-3:
        raise RuntimeError(f"home TCP pose {tcp_pos} unreachable for {scene.robot.name} (error {err:.4f} m)")
    for name in scene.robot.gripper_joints:
        j = model.joint(name)
        qpos[j.qposadr[0]] = scene.robot.gripper_open_qpos
    return qpos


def set_home(scene: Scene, tcp_pos: np.ndarray, tcp_quat: np.ndarray) -> Scene:
    """Give a freshly compiled scene its home posture (the arm at the TCP pose, gripper open); returns it."""
    scene.home_qpos = solve_home_qpos(scene, tcp_pos, tcp_quat)
    return scene
