"""Point-cloud fusion: boxes from rendered views, the moved-object detector, id-less association."""

from __future__ import annotations

import numpy as np
import pytest

from kgm3po.envs import make_env
from kgm3po.knowledge.perception import (
    ObjectCloud,
    PerceptionConfig,
    PointFusion,
    View,
    downsample,
    voxel_keys,
)
from kgm3po.knowledge.sources import GroundTruthSource, PerceptionSource


def test_voxel_downsample_keeps_one_point_per_voxel():
    pts = np.array([[0.001, 0.001, 0.001], [0.004, 0.002, 0.003], [0.015, 0.0, 0.0], [-0.001, 0.0, 0.0]])
    keys, kept = downsample(pts, 0.01)
    assert len(keys) == 3 and np.all(np.diff(keys) > 0)
    assert voxel_keys(pts[:1], 0.01)[0] == voxel_keys(pts[1:2], 0.01)[0]
    cloud = ObjectCloud()
    assert cloud.add(keys, kept) == 3
    assert cloud.add(*downsample(pts + np.array([0.0, 0.0, 0.02]), 0.01)) == 3  # all new voxels
    assert cloud.add(keys, kept) == 0 and len(cloud) == 6


@pytest.fixture(scope="module")
def cube_env():
    env = make_env("pick-cube", "franka", obs_mode="camera+kg", randomisation="none")
    yield env
    env.close()


def _target(env):
    return env.task.cube_names[env.task.target], env.task.target_body


def test_fused_boxes_match_ground_truth(cube_env):
    env = cube_env
    errs = []
    for seed in range(5):
        env.reset(seed=seed)
        gt = GroundTruthSource(env, env.kg.cfg)
        gt.bind_objects(env.kg.objects)
        truth = gt.reset(env.kg.last_frame)
        for name in env.task.cube_names:
            node = env.kg.graph.node(name)
            errs.append(np.linalg.norm(node.box.centre - truth[name].box.centre))
            assert np.all(np.abs(node.box.extent - truth[name].box.extent) < 0.015), name
    assert np.mean(errs) < 0.006 and np.max(errs) < 0.015


def _teleport(env, body, delta):
    m = env.sim.model
    adr = m.jnt_qposadr[m.body_jntadr[body]]
    env.sim.data.qpos[adr : adr + 3] += delta
    env.sim.forward()


def test_moved_cube_is_tracked_at_once(cube_env):
    env = cube_env
    for seed in range(3, 40):  # the first seed whose moved target is still in the wrist view
        env.reset(seed=seed)
        name, body = _target(env)
        src: PerceptionSource = env.kg.source
        iid = src.instances.index(name)
        before = src.beliefs[name].box.centre.copy()
        _teleport(env, body, np.array([0.03, -0.02, 0.0]))
        frame = env.sim.render(env._wrist, depth=True, segmentation="objects")
        if (frame.segmentation == iid).sum() >= 10:
            break
    else:
        pytest.fail("no seed in 3..39 keeps the moved target in the wrist view")
    src.step(frame, 1, refresh=False)
    assert src.beliefs[name].moved
    shift = src.beliefs[name].box.centre - before
    assert np.allclose(shift[:2], [0.03, -0.02], atol=0.006)


def test_seen_through_points_are_deleted():
    fusion = PointFusion(PerceptionConfig())
    env = make_env("pick-cube", "franka", obs_mode="camera+kg", randomisation="none")
    try:
        for seed in range(10):
            env.reset(seed=seed)
            name, body = _target(env)
            src = env.kg.source
            iid = src.instances.index(name)
            if (env.kg.last_frame.segmentation == iid).sum() >= 20:
                break
        fusion = src.fusion
        n0 = len(fusion.clouds[iid])
        _teleport(env, body, np.array([0.0, 0.0, -1.0]))  # gone: the table is seen where it stood
        frame = env.sim.render(env._wrist, depth=True, segmentation="objects")
        out = fusion.track(src.wrist_view(frame), {iid})
        assert iid in out.moved and iid not in out.offsets
        assert len(fusion.clouds[iid]) < n0 / 2
    finally:
        env.close()


def test_id_less_detections_associate_by_overlap_and_label():
    fusion = PointFusion(PerceptionConfig())
    rng = np.random.default_rng(0)
    cube = rng.uniform(-0.02, 0.02, (300, 3)) + np.array([0.5, 0.0, 0.02])
    red, blue = np.eye(4)[0], np.eye(4)[1]
    assert fusion.associate(cube, red, {}, new_id=7) == 7
    emb = {7: red}
    assert fusion.associate(cube + np.array([0.005, 0.0, 0.0]), red, emb, new_id=8) == 7  # overlapping, same label
    assert fusion.associate(cube + np.array([0.005, 0.0, 0.0]), blue, emb, new_id=8) == 8  # overlapping, other label
    assert fusion.associate(cube + np.array([0.2, 0.0, 0.0]), red, emb, new_id=9) == 9  # same label, elsewhere


def test_a_view_without_objects_changes_nothing():
    fusion = PointFusion(PerceptionConfig())
    empty = View(np.full((8, 8), 5.0, np.float32), np.full((8, 8), -1, np.int32), np.eye(3), np.eye(4))
    assert fusion.observe(empty).pixels == {} and fusion.clouds == {}
    assert fusion.track(empty, {2}).moved == set()


def _bar_view(width: int = 2) -> View:
    """A 32x32 view of a wall (id 0) at 1 m with a vertical bar (id 1) ``width`` pixels wide at 0.9 m."""
    depth = np.full((32, 32), 1.0, np.float32)
    seg = np.zeros((32, 32), np.int32)
    depth[4:28, 15 : 15 + width] = 0.9
    seg[4:28, 15 : 15 + width] = 1
    K = np.array([[32.0, 0, 16], [0, 32.0, 16], [0, 0, 1]])
    return View(depth, seg, K, np.eye(4))


def _slanted_view() -> View:
    """A 32x32 view of a wall (id 0) at 1.5 m and a plane (id 1) seen at a grazing angle: its inverse depth
    1 + 0.1 u is affine in the column u, so neighbouring pixels differ by 3-7 % in depth."""
    depth = np.full((32, 32), 1.5, np.float32)
    seg = np.zeros((32, 32), np.int32)
    u = np.arange(32)
    depth[4:28, 4:28] = (1.0 / (1.0 + 0.1 * u[4:28]))[None, :]
    seg[4:28, 4:28] = 1
    K = np.array([[32.0, 0, 16], [0, 32.0, 16], [0, 0, 1]])
    return View(depth, seg, K, np.eye(4))


def test_a_slanted_plane_is_not_a_depth_edge():
    strict = PointFusion(PerceptionConfig(edge_planar=0.0))
    strict.observe(_slanted_view())
    planar = PointFusion(PerceptionConfig())
    planar.observe(_slanted_view())
    kept = planar.clouds[1].points
    assert len(strict.clouds.get(1, ())) < 0.2 * len(kept)
    # every kept point lies on the plane: its inverse depth matches its column
    col = kept[:, 0] / kept[:, 2] * 32 + 16
    assert np.allclose(1.0 / kept[:, 2], 1.0 + 0.1 * col, atol=1e-3)
    # the plane's outline is still an edge: no point from its first or last column
    assert col.min() > 4.5 and col.max() < 26.5
    # and the wall next to it stays dropped on the far side
    wall = planar.clouds[0].points
    wall_col = np.round(wall[:, 0] / wall[:, 2] * 32 + 16).astype(int)
    wall_row = np.round(wall[:, 1] / wall[:, 2] * 32 + 16).astype(int)
    assert not ((wall_row >= 5) & (wall_row < 27) & np.isin(wall_col, [3, 28])).any()


def test_a_slender_object_keeps_its_near_side_edge_pixels():
    # every pixel of a 2-pixel bar is a depth-edge pixel: the two-sided filter alone leaves it empty
    strict = PointFusion(PerceptionConfig(slender_pixels=0))
    strict.observe(_bar_view())
    assert 1 not in strict.clouds
    loose = PointFusion(PerceptionConfig())
    loose.observe(_bar_view())
    assert len(loose.clouds[1]) > 5
    assert np.allclose(loose.clouds[1].points[:, 2], 0.9)  # the bar's own depth, never the wall's
    # the wall's pixels beside the bar are on the far side of the edge and stay dropped
    wall = np.round(loose.clouds[0].points[:, :2] * 32 + 16).astype(int)  # (column, row) of each wall point
    beside = wall[(wall[:, 1] >= 4) & (wall[:, 1] < 28), 0]  # rows the bar spans
    assert 14 not in beside and {10, 12} <= set(beside.tolist())
    # an object wide enough to have edge-free pixels keeps only those
    wide = PointFusion(PerceptionConfig())
    wide.observe(_bar_view(width=6))
    xs = np.unique(np.round(wide.clouds[1].points[:, 0] * 32 / 0.9 + 16).astype(int))
    assert xs.min() > 15 and xs.max() < 20


def test_per_episode_intrinsics_do_not_grow_the_caches():
    # the field of view is randomised per episode: a cache keyed by intrinsics must stay bounded (the pixel
    # rays are computed in the gathering kernel, so only the sources' intrinsics are cached)
    env = make_env("pick-cube", "franka", obs_mode="camera+kg")
    try:
        for seed in range(6):
            env.reset(seed=seed)
        source = env.unwrapped.kg.source
        assert len(source._intrinsics) <= 5  # wrist + four scan cameras
    finally:
        env.close()
