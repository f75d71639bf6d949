"""The delta-EE controller reaches commanded displacements quickly and respects joint limits."""

from __future__ import annotations

import numpy as np
import pytest

from kgm3po.envs import make_env
from kgm3po.sim.geometry import axis_angle_to_quat, quat_error, quat_mul, quat_to_mat, quat_yaw

MOVES = [
    np.r_[1, 0, 0, 0, 0, 0],
    np.r_[0, -1, 0, 0, 0, 0],
    np.r_[0, 0, -1, 0, 0, 0],
    np.r_[0, 0, 0, 0, 0, 1],
    np.r_[0, 0, 0, 1, 0, 0],
    np.r_[0, 0, 0, 0, -1, 0],
    np.r_[1, 1, 1, 0, 0, 0],
    np.r_[-0.6, 0.4, 0.5, 0.3, -0.3, 0.6],
]


@pytest.mark.parametrize("robot", ["franka", "ur5e"])
def test_commanded_displacement_reached_within_two_steps(robot):
    env = make_env("pick-cube", robot, obs_mode="state")
    ctl = env.sim.controller
    rng = np.random.default_rng(0)
    moves = MOVES + [rng.uniform(-1, 1, 6) for _ in range(8)]
    for k, move in enumerate(moves):
        env.reset(seed=k)
        p0, q0 = env.sim.tcp_pose()
        goal_pos = p0 + move[:3] * ctl.config.max_pos_step
        goal_quat = ctl._limit_tilt(quat_mul(axis_angle_to_quat(move[3:] * ctl.config.max_rot_step), q0))
        env.step(np.r_[move, -1.0])
        env.step(np.r_[np.zeros(6), -1.0])
        p, q = env.sim.tcp_pose()
        assert np.linalg.norm(p - goal_pos) < 0.005, (robot, k, move, np.linalg.norm(p - goal_pos))
        assert np.linalg.norm(quat_error(goal_quat, q)) < 0.05, (robot, k, move)


@pytest.mark.parametrize("robot", ["franka", "ur5e"])
def test_joint_targets_stay_inside_limits(robot):
    env = make_env("pick-cube", robot, obs_mode="state")
    ctl = env.sim.controller
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(60):  # drive hard towards the workspace corners
        env.step(np.r_[np.sign(rng.uniform(-1, 1, 6)), 1.0])
        targets = env.sim.data.ctrl[ctl.arm_act]
        assert np.all(targets >= ctl.q_low - 1e-9) and np.all(targets <= ctl.q_high + 1e-9)
        pos = ctl.target_pos
        assert np.all(pos >= np.array(ctl.config.workspace_low) - 1e-9)
        assert np.all(pos <= np.array(ctl.config.workspace_high) + 1e-9)


@pytest.mark.parametrize("robot", ["franka", "ur5e"])
def test_commanded_tilt_stays_in_its_cone_and_yaw_is_free(robot):
    env = make_env("pick-cube", robot, obs_mode="state")
    ctl = env.sim.controller
    env.reset(seed=0)
    home = ctl.home_axis.copy()
    rng = np.random.default_rng(2)
    tilts = []
    for _ in range(30):  # random rotations: unlimited, they would tilt the hand far beyond the cone
        env.step(np.r_[0, 0, 0, rng.uniform(-1, 1, 3), -1.0])
        axis = quat_to_mat(ctl.target_quat)[:, 2]
        tilts.append(np.degrees(np.arccos(np.clip(axis @ home, -1, 1))))
    assert max(tilts) <= np.degrees(ctl.config.max_tilt) + 1e-6 and max(tilts) > 0.5 * np.degrees(ctl.config.max_tilt)
    env.reset(seed=0)
    yaw0 = quat_yaw(ctl.target_quat)
    for _ in range(3):
        env.step(np.r_[0, 0, 0, 0, 0, 1.0, -1.0])
    turned = (quat_yaw(ctl.target_quat) - yaw0 + np.pi) % (2 * np.pi) - np.pi
    assert abs(abs(turned) - 3 * ctl.config.max_rot_step) < 1e-6  # yaw about the approach axis is not limited
