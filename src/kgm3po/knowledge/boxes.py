"""Gravity-aligned oriented boxes (yaw only) for scene-graph nodes: fitting, overlap and containment.

World frame = robot base frame, z up. Speed (timeit, best of 7, a shared 2-vCPU Xeon VM, numpy 2.4, shapely 2.2):
``fit_box`` takes 65-90 µs for 50-200 points of a noisy partial view of a cube, 60 µs for 50 and 100-150 µs for
200 points spread over all six faces (their exactly collinear side-face projections are GEOS's slow case for the
hull); ``footprint_intersections`` ~0.15-0.2 ms for 15 tilted pairs at once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

# Corner signs in box units, bottom face then top face, each counter-clockwise seen from above.
_SIGNS = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=np.float64,
)
_HALF_PI = 0.5 * np.pi
_CORNER_U = np.array([-1.0, 1.0, 1.0, -1.0])  # footprint corners in half-extent units, counter-clockwise
_CORNER_V = np.array([-1.0, -1.0, 1.0, 1.0])
_NEXT4 = np.array([1, 2, 3, 0])


def canonical_yaw(yaw: float) -> float:
    """``yaw`` wrapped into [-pi/2, pi/2); a box is symmetric under a half turn."""
    return float((yaw + _HALF_PI) % np.pi - _HALF_PI)


@dataclass(eq=False)
class Box:
    """A box rotated only about world z; ``extent`` holds full side lengths along its own axes."""

    centre: np.ndarray
    """(3,) centre in the world frame (m)."""
    extent: np.ndarray
    """(3,) full side lengths along the box's x, y, z axes (m), not half sizes."""
    yaw: float = 0.0
    """Rotation about world z (rad); the box x axis is (cos yaw, sin yaw, 0)."""

    def __post_init__(self) -> None:
        self.centre = np.asarray(self.centre, dtype=np.float64).reshape(3).copy()
        self.extent = np.asarray(self.extent, dtype=np.float64).reshape(3).copy()
        self.yaw = float(self.yaw)
        if not (np.isfinite(self.centre).all() and np.isfinite(self.extent).all() and np.isfinite(self.yaw)):
            raise ValueError(f"Box needs finite values, got centre={self.centre}, extent={self.extent}, yaw={self.yaw}")
        if (self.extent < 0).any():
            raise ValueError(f"Box extents must be >= 0, got {self.extent}")

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) world-from-box rotation."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def corners(self) -> np.ndarray:
        """(8, 3) world corners: the bottom face then the top face, each counter-clockwise from above."""
        return self.centre + (_SIGNS * (0.5 * self.extent)) @ self.rotation.T

    def footprint(self) -> np.ndarray:
        """(4, 2) xy corners of the footprint rectangle, counter-clockwise."""
        return footprint_corners(self.centre[None], self.extent[None], np.array([self.yaw]))[0]

    @property
    def z_range(self) -> tuple[float, float]:
        """(zmin, zmax) of the box."""
        h = 0.5 * self.extent[2]
        return float(self.centre[2] - h), float(self.centre[2] + h)

    @property
    def xy_bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax): the world axis-aligned bounds of the footprint."""
        c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
        ex, ey = float(self.extent[0]), float(self.extent[1])
        hx, hy = 0.5 * (c * ex + s * ey), 0.5 * (s * ex + c * ey)
        x, y = float(self.centre[0]), float(self.centre[1])
        return x - hx, y - hy, x + hx, y + hy

    @property
    def volume(self) -> float:
        return float(np.prod(self.extent))

    @property
    def footprint_area(self) -> float:
        return float(self.extent[0] * self.extent[1])

    def copy(self) -> Box:
        return Box(self.centre.copy(), self.extent.copy(), self.yaw)


def footprint_corners(centres: np.ndarray, extents: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """(n, 4, 2) counter-clockwise footprint corners of n boxes given as (n, 3), (n, 3), (n,) arrays."""
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    u, v = _CORNER_U * (0.5 * extents[:, :1]), _CORNER_V * (0.5 * extents[:, 1:2])  # (n, 4) in the box frame
    return np.stack([centres[:, :1] + c * u - s * v, centres[:, 1:2] + s * u + c * v], -1)


def aabb_half_extents(extents: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """(n, 2) half sizes along world x and y of the footprints' axis-aligned bounds."""
    c, s = np.abs(np.cos(yaws)), np.abs(np.sin(yaws))
    ex, ey = extents[:, 0], extents[:, 1]
    return 0.5 * np.stack([c * ex + s * ey, s * ex + c * ey], -1)


def _clipped_edges(x: np.ndarray, y: np.ndarray, hx: np.ndarray, hy: np.ndarray) -> tuple[np.ndarray, ...]:
    """The parts [a, b] of the edges of closed polygons (x, y) (m, 4) inside the boxes [-hx, hx] x [-hy, hy]
    (m, 1) (Liang-Barsky; no edge may be parallel to an axis): per polygon, the sums of cross(a, b) and of b - a.
    """
    dx, dy = x[:, _NEXT4] - x, y[:, _NEXT4] - y
    t0, t1 = np.zeros(x.shape), np.ones(x.shape)
    for p, dp, h in ((x, dx, hx), (y, dy, hy)):
        inv = 1.0 / dp
        ta, tb = (-h - p) * inv, (h - p) * inv
        t0 = np.maximum(t0, np.minimum(ta, tb))
        t1 = np.minimum(t1, np.maximum(ta, tb))
    dt = np.maximum(t1 - t0, 0.0)  # the clipped part is empty where t1 <= t0
    ax, ay = x + t0 * dx, y + t0 * dy
    cross = ax * (dt * dy) - ay * (dt * dx)  # cross(a, b) = cross(a, b - a)
    return cross.sum(1), (dt * dx).sum(1), (dt * dy).sum(1)


def footprint_intersections(
    centres: np.ndarray, extents: np.ndarray, yaws: np.ndarray, ii: np.ndarray, jj: np.ndarray
) -> np.ndarray:
    """(m,) footprint intersection areas of the pairs (ii[k], jj[k]) of boxes given as (n, 3), (n, 3), (n,) arrays.

    Pairs whose yaws agree modulo 90° have a closed form. For the others the boundary of the intersection is the
    parts of each rectangle's edges inside the other (no edges are collinear then): the shoelace sum over those.
    """
    ii, jj = np.asarray(ii, dtype=np.int64), np.asarray(jj, dtype=np.int64)
    if len(ii) == 0:
        return np.zeros(0)
    half = 0.5 * extents[:, :2]
    dyaw = yaws[jj] - yaws[ii]
    c, s = np.cos(dyaw), np.sin(dyaw)
    ac, as_ = np.abs(c), np.abs(s)
    ci, si = np.cos(yaws[ii]), np.sin(yaws[ii])
    d = centres[jj, :2] - centres[ii, :2]
    du, dv = ci * d[:, 0] + si * d[:, 1], ci * d[:, 1] - si * d[:, 0]  # j's centre in i's frame
    hi, hj = half[ii], half[jj]
    ju, jv = ac * hj[:, 0] + as_ * hj[:, 1], as_ * hj[:, 0] + ac * hj[:, 1]  # j's bounds there
    ou = np.minimum(du + ju, hi[:, 0]) - np.maximum(du - ju, -hi[:, 0])
    ov = np.minimum(dv + jv, hi[:, 1]) - np.maximum(dv - jv, -hi[:, 1])
    area = np.maximum(ou, 0.0) * np.maximum(ov, 0.0)  # exact for aligned pairs, an upper bound otherwise
    tilted = ac * as_ > 1e-7
    area[tilted & ((hi.min(1) <= 0.0) | (hj.min(1) <= 0.0))] = 0.0  # a degenerate rectangle covers no area
    k = np.flatnonzero(tilted & (area > 0.0))
    if len(k):
        c, s, du, dv = c[k, None], s[k, None], du[k, None], dv[k, None]
        hi, hj = hi[k], hj[k]
        # rows 0..m-1: j's corners in i's frame, clipped by i; rows m..2m-1: i's corners in j's frame, clipped by j
        xs, ys = _CORNER_U * hj[:, :1], _CORNER_V * hj[:, 1:]
        px, py = _CORNER_U * hi[:, :1] - du, _CORNER_V * hi[:, 1:] - dv
        x = np.concatenate([c * xs - s * ys + du, c * px + s * py])
        y = np.concatenate([s * xs + c * ys + dv, c * py - s * px])
        cross, ex, ey = _clipped_edges(
            x, y, np.concatenate([hi[:, :1], hj[:, :1]]), np.concatenate([hi[:, 1:], hj[:, 1:]])
        )
        m = len(k)
        # The j-frame parts a = R a' + t: cross(a, b) = cross(a', b') + cross(t, R (b' - a')).
        c, s, du, dv = c[:, 0], s[:, 0], du[:, 0], dv[:, 0]
        rx, ry = c * ex[m:] - s * ey[m:], s * ex[m:] + c * ey[m:]
        area[k] = 0.5 * (cross[:m] + cross[m:] + du * ry - dv * rx)
    return area


def footprint_intersection(a: Box, b: Box) -> float:
    """Area of the intersection of the two footprint rectangles (m²)."""
    ax0, ay0, ax1, ay1 = a.xy_bounds
    bx0, by0, bx1, by1 = b.xy_bounds
    if min(ax1, bx1) <= max(ax0, bx0) or min(ay1, by1) <= max(ay0, by0):
        return 0.0
    centres, extents, yaws = stack_boxes([a, b])
    return float(footprint_intersections(centres, extents, yaws, np.array([0]), np.array([1]))[0])


def z_overlap(a: Box, b: Box) -> float:
    """Length of the overlap of the two z ranges (m), 0 when they are apart."""
    a0, a1 = a.z_range
    b0, b1 = b.z_range
    return max(0.0, min(a1, b1) - max(a0, b0))


def intersection_volume(a: Box, b: Box) -> float:
    """Volume shared by two gravity-aligned boxes (m³)."""
    dz = z_overlap(a, b)
    return 0.0 if dz <= 0.0 else footprint_intersection(a, b) * dz


def box_iou(a: Box, b: Box) -> float:
    """3-D intersection over union of two gravity-aligned boxes."""
    inter = intersection_volume(a, b)
    union = a.volume + b.volume - inter
    return inter / union if union > 0.0 else 0.0


# Eight directions 45 degrees apart, counter-clockwise: the extreme points along them span an octagon.
_OCTANTS = np.array([[1.0, 1.0, 0.0, -1.0, -1.0, -1.0, 0.0, 1.0], [0.0, 1.0, 1.0, 1.0, 0.0, -1.0, -1.0, -1.0]])
_NEXT = np.array([1, 2, 3, 4, 5, 6, 7, 0])
_FILTER_ABOVE = 128  # below this many points the prefilter costs more than it saves


def _hull_candidates(d: np.ndarray, eps: float) -> np.ndarray:
    """The points that may be convex hull vertices (Akl-Toussaint): the extreme points along eight directions
    and the points more than ``eps`` (an area) outside the octagon they span. GEOS's hull is slow on the many
    collinear points that box side faces project to; from a few hundred points on this filter halves its cost.
    """
    v = d[(d @ _OCTANTS).argmax(0)]  # (8, 2) counter-clockwise, possibly repeated
    e = v[_NEXT] - v
    # cross(e_k, p - v_k) >= 0 for every k: p is inside the octagon (or on its border) and can be dropped.
    normal = e[:, ::-1] * (-1.0, 1.0)
    cross = normal @ d.T - (normal * v).sum(1, keepdims=True)
    return np.concatenate([v, d[cross.min(0) < -eps]])


def fit_box(points: np.ndarray, min_extent: float = 0.005) -> Box:
    """Gravity-aligned oriented box of an (N, 3) point set.

    The footprint rectangle is the smaller of two candidates: the one aligned with the principal axis of the
    xy spread (PCA; its x axis is the principal eigenvector) and the minimum-area rectangle over the convex hull
    edges (which settles isotropic footprints such as squares, where PCA is ambiguous). The centre is the middle
    of the footprint and z ranges (not the mean of the points), extents are floored at ``min_extent`` and the
    yaw is wrapped into [-pi/2, pi/2). For a hull-edge rectangle, x is its longer side.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"fit_box expects an (N, 3) point array, got shape {pts.shape}")
    n = len(pts)
    if n == 0:
        raise ValueError("fit_box needs at least one point, got an empty (0, 3) array")
    xy = pts[:, :2]
    mx, my = (xy.sum(0) * (1.0 / n)).tolist()
    z0, z1 = float(pts[:, 2].min()), float(pts[:, 2].max())
    if not (math.isfinite(mx) and math.isfinite(my) and math.isfinite(z0) and math.isfinite(z1)):
        raise ValueError("fit_box got non-finite points (NaN or inf)")
    d = xy - (mx, my)
    (cxx, cxy), (_, cyy) = (d.T @ d).tolist()
    theta = np.array([0.5 * math.atan2(2.0 * cxy, cxx - cyy)])
    support = d  # points whose extents along any direction equal those of the whole set
    if n >= 3:
        cand = _hull_candidates(d, 1e-9 * (cxx + cyy) / n) if n > _FILTER_ABOVE else d
        support = shapely.get_coordinates(shapely.convex_hull(shapely.linestrings(cand)))
        if len(support) >= 4:  # a closed polygon ring: also try each edge direction
            edge = support[1:] - support[:-1]
            theta = np.concatenate([theta, np.arctan2(edge[:, 1], edge[:, 0])])
    m = len(theta)
    both = np.concatenate([theta, theta + _HALF_PI])  # each candidate's x axis, then its y axis
    proj = support @ np.stack([np.cos(both), np.sin(both)])  # (k, 2m)
    lo, hi = proj.min(0), proj.max(0)
    ext = hi - lo
    area = ext[:m] * ext[m:]
    best = 0 if area[0] <= area.min() * (1.0 + 1e-9) + 1e-15 else int(area.argmin())

    yaw = float(theta[best])
    ext_u, ext_v = float(ext[best]), float(ext[m + best])
    mid_u, mid_v = 0.5 * float(lo[best] + hi[best]), 0.5 * float(lo[m + best] + hi[m + best])
    cb, sb = math.cos(yaw), math.sin(yaw)
    cx, cy = mx + mid_u * cb - mid_v * sb, my + mid_u * sb + mid_v * cb
    if best > 0 and ext_u < ext_v:  # a hull-edge rectangle: make x the long side, as PCA would
        yaw += _HALF_PI
        ext_u, ext_v = ext_v, ext_u
    box = Box.__new__(Box)  # skips the validation in __post_init__: the values are finite by construction
    box.centre = np.array([cx, cy, 0.5 * (z0 + z1)])
    box.extent = np.array([max(ext_u, min_extent), max(ext_v, min_extent), max(z1 - z0, min_extent)])
    box.yaw = canonical_yaw(yaw)
    return box


def stack_boxes(boxes: Sequence[Box]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centres (n, 3), extents (n, 3), yaws (n,)) of a list of boxes."""
    if not boxes:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    centres = np.array([b.centre for b in boxes])
    extents = np.array([b.extent for b in boxes])
    yaws = np.array([b.yaw for b in boxes])
    return centres, extents, yaws
