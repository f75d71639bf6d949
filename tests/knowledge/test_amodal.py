"""Amodal completion on hand-built boxes: a closed drawer's front panel, a pulled drawer, a mounted handle, and
the cases the priors must leave alone."""

from __future__ import annotations

import numpy as np
import pytest

from kgm3po.knowledge.amodal import AmodalConfig, complete
from kgm3po.knowledge.boxes import Box

CFG = AmodalConfig()
FLAGS = {
    "cabinet": frozenset({"container"}),
    "drawer": frozenset({"openable", "movable", "container"}),
    "handle": frozenset({"graspable", "movable"}),
    "cube": frozenset({"graspable", "movable"}),
}


def cabinet(yaw: float = 0.0) -> Box:
    """24 cm deep (box x), 30 cm wide, 16 cm tall; its front faces -x (the robot) before ``yaw``."""
    return Box(np.array([0.65, 0.0, 0.08]), np.array([0.24, 0.30, 0.16]), yaw)


def rotated(x: float, y: float, yaw: float) -> np.ndarray:
    """A point given in the cabinet frame (origin at its centre), in the world."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([0.65 + c * x - s * y, s * x + c * y])


def panel(front_x: float, yaw: float = 0.0, thickness: float = 0.006) -> Box:
    """The visible front panel of the drawer: its outer face at ``front_x`` in the cabinet frame."""
    cx, cy = rotated(front_x + thickness / 2, 0.0, yaw)
    return Box(np.array([cx, cy, 0.08]), np.array([thickness, 0.27, 0.13]), yaw)


@pytest.mark.parametrize("yaw", [0.0, 0.3, -0.45, 1.2])
def test_closed_drawer_extends_to_the_cabinet_depth(yaw):
    boxes = {"cabinet": cabinet(yaw), "drawer": panel(-0.12, yaw)}
    out = complete(boxes, FLAGS, CFG)
    drawer = out["drawer"]
    depth = 0.24 - CFG.back_clearance
    centre = rotated(-0.12 + depth / 2, 0.0, yaw)
    np.testing.assert_allclose(drawer.centre, [*centre, 0.08], atol=1e-9)
    extent = sorted(drawer.extent[:2])
    np.testing.assert_allclose(extent, sorted([depth, 0.27]), atol=1e-9)
    assert drawer.extent[2] == pytest.approx(0.13)
    assert "cabinet" not in out  # the host is left as perceived


def test_pulled_drawer_keeps_its_depth_and_moves_with_its_front():
    pulled = panel(-0.12 - 0.10)
    drawer = complete({"cabinet": cabinet(), "drawer": pulled}, FLAGS, CFG)["drawer"]
    depth = 0.24 - CFG.back_clearance
    assert drawer.centre[0] == pytest.approx(0.65 - 0.22 + depth / 2)
    # a drawer seen deeper than half its cabinet is left as perceived
    deep = Box(np.array([0.60, 0.0, 0.08]), np.array([0.15, 0.27, 0.13]))
    assert complete({"cabinet": cabinet(), "drawer": deep}, FLAGS, CFG) == {}


def test_handle_in_front_of_the_drawer_reaches_back_to_it():
    bar = Box(np.array([0.65 - 0.12 - 0.055, 0.0, 0.08]), np.array([0.016, 0.016, 0.08]))
    mounts: dict = {}
    out = complete({"cabinet": cabinet(), "drawer": panel(-0.12), "handle": bar}, FLAGS, CFG, mounts)
    assert set(mounts) == {"handle"} and mounts["handle"][0] == "drawer"
    np.testing.assert_allclose(mounts["handle"][1], [-1.0, 0.0, 0.0], atol=1e-12)  # the drawer slides out along -x
    handle = out["handle"]
    assert handle.centre[0] - handle.extent[0] / 2 == pytest.approx(0.65 - 0.12 - 0.055 - 0.008)
    assert handle.centre[0] + handle.extent[0] / 2 == pytest.approx(0.65 - 0.12)
    assert handle.extent[2] == pytest.approx(0.08)


def test_negative_cases():
    # no openable part: nothing to complete
    assert complete({"cabinet": cabinet(), "cube": Box(np.array([0.4, 0.0, 0.02]), np.full(3, 0.04))}, FLAGS, CFG) == {}
    # an openable part outside every fixed container's footprint is left alone
    stray = Box(np.array([0.2, 0.4, 0.08]), np.array([0.006, 0.27, 0.13]))
    assert complete({"cabinet": cabinet(), "drawer": stray}, FLAGS, CFG) == {}
    # a cube on the table in front of the drawer (below its front) and one far in front are not mounted
    low = Box(np.array([0.65 - 0.12 - 0.03, 0.0, 0.0]), np.full(3, 0.02))
    far = Box(np.array([0.65 - 0.12 - 0.2, 0.0, 0.08]), np.full(3, 0.04))
    for cube in (low, far):
        out = complete({"cabinet": cabinet(), "drawer": panel(-0.12), "cube": cube}, FLAGS, CFG)
        assert set(out) == {"drawer"}
    # switched off
    off = AmodalConfig(enabled=False)
    assert complete({"cabinet": cabinet(), "drawer": panel(-0.12)}, FLAGS, off) == {}
