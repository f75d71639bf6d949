"""Camera images: shapes, segmentation ids, and depth that back-projects onto true object surfaces."""

from __future__ import annotations

import numpy as np
import pytest

from kgm3po.sim.rendering import Renderer, camera_pose, intrinsics
from kgm3po.sim.scene import SCAN_CAMERAS, WRIST_CAMERA


def box_surface_distance(points: np.ndarray, centre: np.ndarray, rot: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Unsigned distance of world points to the surface of an oriented box."""
    local = (points - centre) @ rot
    q = np.abs(local) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return np.abs(outside + inside)


def _backproject(depth: np.ndarray, K: np.ndarray, pose: np.ndarray, pixels: np.ndarray | None = None) -> np.ndarray:
    """World points (N, 3) of the given (N, 2) ``[u, v]`` pixels, or of every pixel when ``pixels`` is None."""
    if pixels is None:
        v, u = np.indices(depth.shape)
        u, v = u.ravel(), v.ravel()
    else:
        u, v = pixels[:, 0], pixels[:, 1]
    d = depth[v, u].astype(np.float64)
    pts = np.stack([(u - K[0, 2]) * d / K[0, 0], (v - K[1, 2]) * d / K[1, 1], d], axis=1)
    return pts @ pose[:3, :3].T + pose[:3, 3]


@pytest.mark.parametrize("camera", [WRIST_CAMERA, *SCAN_CAMERAS])
@pytest.mark.parametrize("mode", ["fast", "full"])
def test_depth_backprojects_onto_cube_surfaces(camera_env, camera, mode):
    env = camera_env
    sim = env.sim
    env.reset(seed=5)
    cam = sim.model.camera(camera).id
    frame = sim.render(cam, 64, 64, mode, rgb=False, depth=True, segmentation=True)
    K = intrinsics(sim.model, cam, 64, 64)
    pose = camera_pose(sim.data, cam)
    seen = 0
    for name, _body in zip(env.task.cube_names, env.task.cube_bodies, strict=True):
        inst = sim.scene.instance_id(name)
        v, u = np.nonzero(frame.segmentation == inst)
        if len(u) < 3:
            continue
        seen += 1
        pts = _backproject(frame.depth, K, pose, np.stack([u, v], axis=1))
        geom = sim.model.geom(name).id
        dist = box_surface_distance(
            pts, sim.data.geom_xpos[geom], sim.data.geom_xmat[geom].reshape(3, 3), sim.model.geom_size[geom]
        )
        assert np.max(dist) < 0.005, (camera, mode, name, np.max(dist))
    assert seen >= 1, f"no cube visible from {camera}"


def test_image_formats(camera_env):
    sim = camera_env.sim
    camera_env.reset(seed=0)
    frame = sim.render(WRIST_CAMERA, rgb=True, depth=True, segmentation=True)
    assert frame.rgb.shape == (64, 64, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (64, 64) and frame.depth.dtype == np.float32
    assert frame.segmentation.dtype == np.int32
    ids = set(np.unique(frame.segmentation).tolist())
    assert ids <= set(range(-1, len(sim.scene.instances)))
    assert sim.scene.instance_id("table") in ids
    assert frame.rgb.std() > 5  # not blank


def test_render_size_is_configurable(camera_env):
    sim = camera_env.sim
    frame = sim.render(WRIST_CAMERA, 96, 80, "fast", depth=True)
    assert frame.rgb.shape == (80, 96, 3) and frame.depth.shape == (80, 96)


def test_unknown_render_mode_is_rejected(camera_env):
    with pytest.raises(ValueError, match="valid modes: fast, full"):
        Renderer(camera_env.sim.model, 64, 64, "pretty")
