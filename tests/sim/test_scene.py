"""Scene assembly: robots come from installed packages, instances and cameras are in place."""

from __future__ import annotations

import numpy as np
import pytest

from kgm3po.sim import assets
from kgm3po.sim.controller import set_home
from kgm3po.sim.robots import robot_spec
from kgm3po.sim.scene import DOWN_QUAT, SCAN_CAMERAS, WRIST_CAMERA, SceneBuilder


def test_robot_assets_are_installed_files():
    assert (assets.franka_assets_dir() / "meshes" / "visual" / "link0.stl").is_file()
    assert assets.ur5e_xml().is_file() and assets.robotiq_2f85_xml().is_file()


@pytest.mark.parametrize("robot,dof", [("franka", 7), ("ur5e", 6)])
def test_scene_has_robot_cameras_and_instances(robot, dof):
    b = SceneBuilder(robot)
    b.add_box("box", (0.02, 0.02, 0.02), (1, 0, 0, 1))
    scene = set_home(b.compile(), np.array([0.45, 0.0, 0.22]), DOWN_QUAT)
    m = scene.model
    assert scene.robot.dof == dof
    for cam in (WRIST_CAMERA, *SCAN_CAMERAS):
        assert m.camera(cam).id >= 0
    assert scene.instances[:2] == ["table", "robot"]
    assert scene.geom_instance[m.geom("box").id] == scene.instance_id("box")
    assert len(scene.robot_geoms) > 5
    if robot == "ur5e":
        assert m.opt.cone == 1 and m.opt.impratio == 10.0  # the 2F-85 needs both


def test_unknown_robot():
    with pytest.raises(ValueError, match="valid robots: franka, ur5e"):
        robot_spec("kuka")


def test_unreachable_home_is_reported():
    with pytest.raises(RuntimeError, match="unreachable"):
        set_home(SceneBuilder("ur5e").compile(), np.array([2.0, 0.0, 0.2]), DOWN_QUAT)


def test_axis_angle_round_trip():
    from kgm3po.sim.geometry import axis_angle_to_quat, quat_error

    rng = np.random.default_rng(0)
    for _ in range(20):
        axis = rng.normal(size=3)
        v = axis / np.linalg.norm(axis) * rng.uniform(0.01, 3.0)
        q = axis_angle_to_quat(v)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12
        np.testing.assert_allclose(quat_error(q, np.array([1.0, 0, 0, 0])), v, atol=1e-9)
