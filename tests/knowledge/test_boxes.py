"""Gravity-aligned boxes: fitting to point sets, footprint overlap, IoU and containment."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from kgm3po.knowledge.boxes import (
    Box,
    box_iou,
    canonical_yaw,
    fit_box,
    footprint_corners,
    footprint_intersection,
    footprint_intersections,
    intersection_volume,
    z_overlap,
)


def surface_points(box: Box, n: int, seed: int = 0, noise: float = 0.0) -> np.ndarray:
    """About n points spread uniformly over each of the six faces of ``box`` (at least 8 on each), with
    Gaussian noise of standard deviation ``noise`` (m)."""
    rng = np.random.default_rng(seed)
    e = box.extent
    face_area = np.array([e[1] * e[2], e[0] * e[2], e[0] * e[1]])
    per_face = np.maximum(np.round(0.5 * n * face_area / face_area.sum()), 8).astype(int)
    axis = np.repeat(np.arange(3), 2 * per_face)
    local = rng.uniform(-0.5, 0.5, (len(axis), 3)) * e
    local[np.arange(len(axis)), axis] = np.tile([-0.5, 0.5], len(axis) // 2) * e[axis]
    return box.centre + local @ box.rotation.T + rng.normal(0.0, noise, local.shape)


def yaw_error(a: float, b: float, period: float) -> float:
    d = (a - b) % period
    return min(d, period - d)


@pytest.mark.parametrize(
    ("extent", "yaw_deg", "period_deg"),
    [
        ((0.20, 0.10, 0.08), 0.0, 180.0),
        ((0.20, 0.10, 0.08), 40.0, 180.0),
        ((0.20, 0.10, 0.08), -40.0, 180.0),
        ((0.12, 0.05, 0.30), 75.0, 180.0),
        ((0.06, 0.06, 0.06), 30.0, 90.0),  # square footprint: PCA is ambiguous, the yaw only defined mod 90°
        ((0.06, 0.06, 0.06), -15.0, 90.0),
        ((0.30, 0.15, 0.006), 25.0, 180.0),  # thin plate
    ],
)
def test_fit_box_recovers_known_boxes(extent, yaw_deg, period_deg):
    truth = Box(np.array([0.45, -0.12, 0.03]), np.array(extent), math.radians(yaw_deg))
    fit = fit_box(surface_points(truth, 200, noise=0.0003))
    np.testing.assert_allclose(fit.centre, truth.centre, atol=0.002)
    got = np.sort(fit.extent[:2]) if period_deg == 90.0 else fit.extent[:2]
    want = np.sort(truth.extent[:2]) if period_deg == 90.0 else truth.extent[:2]
    np.testing.assert_allclose(got, want, atol=0.003)
    assert fit.extent[2] == pytest.approx(truth.extent[2], abs=0.003)
    assert math.degrees(yaw_error(fit.yaw, truth.yaw, math.radians(period_deg))) < 2.0
    assert -math.pi / 2 <= fit.yaw < math.pi / 2


def test_fit_box_square_beats_pca():
    # A filled square has an isotropic xy spread; only the minimum-area rectangle gets its yaw right.
    truth = Box(np.array([0.0, 0.0, 0.05]), np.array([0.1, 0.1, 0.1]), math.radians(20.0))
    fit = fit_box(surface_points(truth, 400, seed=3))
    assert fit.footprint_area == pytest.approx(0.01, rel=0.02)
    assert math.degrees(yaw_error(fit.yaw, truth.yaw, math.pi / 2)) < 1.0


def test_fit_box_centre_is_the_middle_not_the_mean():
    # Many points on one end must not pull the centre.
    pts = np.array([[0.0, 0.0, 0.0], [0.1, 0.02, 0.04]] + [[0.0, 0.0, 0.0]] * 50, dtype=float)
    fit = fit_box(pts)
    np.testing.assert_allclose(fit.centre, [0.05, 0.01, 0.02], atol=1e-12)


def test_fit_box_degenerate_sets():
    one = fit_box(np.array([[0.3, -0.2, 0.1]]), min_extent=0.01)
    np.testing.assert_allclose(one.centre, [0.3, -0.2, 0.1])
    np.testing.assert_allclose(one.extent, [0.01, 0.01, 0.01])
    assert one.yaw == 0.0

    t = np.linspace(0.0, 1.0, 11)
    line = np.stack([0.1 + 0.2 * t, 0.2 * t, np.full_like(t, 0.05)], 1)  # 45° in xy, flat in z
    fit = fit_box(line)
    assert fit.yaw == pytest.approx(math.pi / 4)
    np.testing.assert_allclose(fit.extent, [0.2 * math.sqrt(2), 0.005, 0.005])
    np.testing.assert_allclose(fit.centre, [0.2, 0.1, 0.05])

    same = fit_box(np.tile([[1.0, 2.0, 3.0]], (5, 1)))
    np.testing.assert_allclose(same.centre, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(same.extent, [0.005] * 3)

    flat = fit_box(np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.05, 0.0], [0.0, 0.05, 0.0]]))
    np.testing.assert_allclose(flat.extent, [0.1, 0.05, 0.005])
    assert flat.yaw == pytest.approx(0.0, abs=1e-12)


def test_fit_box_rejects_bad_input():
    with pytest.raises(ValueError, match="at least one point"):
        fit_box(np.zeros((0, 3)))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        fit_box(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        fit_box(np.array([[0.0, 0.0, np.nan], [1.0, 1.0, 1.0]]))


def test_box_geometry():
    box = Box(np.array([1.0, 2.0, 0.5]), np.array([0.4, 0.2, 1.0]), math.pi / 2)
    np.testing.assert_allclose(box.rotation @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    fp = box.footprint()
    np.testing.assert_allclose(fp, [[1.1, 1.8], [1.1, 2.2], [0.9, 2.2], [0.9, 1.8]], atol=1e-12)
    x, y = fp[:, 0], fp[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) == pytest.approx(0.08)  # counter-clockwise
    corners = box.corners()
    assert corners.shape == (8, 3)
    np.testing.assert_allclose(corners[:4, 2], 0.0)
    np.testing.assert_allclose(corners[4:, 2], 1.0)
    np.testing.assert_allclose(corners[:4, :2], fp, atol=1e-12)
    assert box.z_range == (0.0, 1.0)
    np.testing.assert_allclose(box.xy_bounds, (0.9, 1.8, 1.1, 2.2), atol=1e-12)
    assert box.volume == pytest.approx(0.08)
    assert box.footprint_area == pytest.approx(0.08)
    twin = box.copy()
    twin.centre[0] = 5.0
    assert box.centre[0] == 1.0
    assert canonical_yaw(math.pi / 2) == pytest.approx(-math.pi / 2)
    assert canonical_yaw(3.0) == pytest.approx(3.0 - math.pi)
    with pytest.raises(ValueError, match=">= 0"):
        Box(np.zeros(3), np.array([1.0, -1.0, 1.0]))


def unit(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0, size: float = 1.0) -> Box:
    return Box(np.array([x, y, z]), np.full(3, size), yaw)


def test_iou():
    a = unit()
    assert box_iou(a, a.copy()) == pytest.approx(1.0)
    assert box_iou(a, unit(x=2.0)) == 0.0
    assert box_iou(a, unit(z=1.5)) == 0.0
    assert box_iou(a, unit(x=0.5)) == pytest.approx(1.0 / 3.0)  # half of each overlaps: 0.5 / 1.5
    assert box_iou(a, unit(x=0.5, z=0.5)) == pytest.approx(0.25 / 1.75)
    assert box_iou(a, unit(size=0.5)) == pytest.approx(0.125)  # a small box inside: its own volume over a's


def test_footprint_intersection_rotated():
    # A unit square and itself turned by 45° meet in a regular octagon of inradius 1/2: area 2 (sqrt(2) - 1).
    a, b = unit(), unit(yaw=math.pi / 4)
    assert footprint_intersection(a, b) == pytest.approx(2.0 * (math.sqrt(2.0) - 1.0))
    # The 45° square's corner pokes into a square beside it: a right isosceles triangle of height ``tip``.
    c = unit(x=1.1)
    tip = math.sqrt(0.5) - 0.6  # how far the corner of b reaches past x = 0.6, the left edge of c
    assert footprint_intersection(b, c) == pytest.approx(tip**2)
    assert footprint_intersection(a, unit(x=1.0)) == 0.0
    assert footprint_intersection(a, unit(x=0.25, y=0.5)) == pytest.approx(0.375)
    assert z_overlap(a, unit(z=0.7)) == pytest.approx(0.3)
    assert z_overlap(a, unit(z=3.0)) == 0.0


def test_intersection_volume_as_a_fraction_of_the_inner_box():
    def fraction_inside(inner: Box, outer: Box) -> float:
        return intersection_volume(inner, outer) / inner.volume

    outer = Box(np.array([0.0, 0.0, 0.5]), np.array([1.0, 1.0, 1.0]))
    assert fraction_inside(unit(z=0.5, size=0.5), outer) == pytest.approx(1.0)
    assert fraction_inside(unit(z=1.0, size=0.5), outer) == pytest.approx(0.5)  # top half above the rim
    assert fraction_inside(unit(x=0.5, z=0.5, size=0.5), outer) == pytest.approx(0.5)  # half through a wall
    assert fraction_inside(unit(x=3.0, size=0.5), outer) == 0.0
    assert fraction_inside(unit(z=0.5, size=2.0), outer) == pytest.approx(1.0 / 8.0)  # bigger than the outer
    assert fraction_inside(unit(z=0.5, yaw=math.pi / 4, size=0.5), outer) == pytest.approx(1.0)


def test_footprint_intersections_match_polygon_clipping():
    rng = np.random.default_rng(7)
    n = 120
    centres = np.c_[rng.uniform(-0.1, 0.1, (n, 2)), np.zeros(n)]
    extents = rng.uniform(0.01, 0.2, (n, 3))
    yaws = rng.uniform(-4.0, 4.0, n)
    yaws[:30] = np.round(yaws[:30] / (np.pi / 2)) * (np.pi / 2) + rng.choice([0.0, 1e-9, 1e-4], 30)  # (near) aligned
    extents[30:33, 1] = 0.0  # degenerate rectangles
    centres[33:36] = centres[36:39]  # concentric pairs, one often inside the other
    ii, jj = rng.integers(n, size=3000), rng.integers(n, size=3000)
    ii[:3], jj[:3] = np.arange(33, 36), np.arange(36, 39)
    got = footprint_intersections(centres, extents, yaws, ii, jj)
    corners = footprint_corners(centres, extents, yaws)
    want = shapely.area(shapely.intersection(shapely.polygons(corners[ii]), shapely.polygons(corners[jj])))
    assert (want > 0).mean() > 0.3  # the sample exercises overlapping pairs
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-10)
    assert footprint_intersections(centres, extents, yaws, np.zeros(0, int), np.zeros(0, int)).shape == (0,)
