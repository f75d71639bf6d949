"""Instance masks from simulator geometry instead of a second render pass.

Every pixel of the RGB pass's depth buffer is back-projected to a world point and tested against the analytic
surface of each scene-object geom (boxes, cylinders, spheres, capsules at their current poses): the pixel
takes the instance of the geom whose surface it lies on, ``occluder`` when it hit something that is no
object (the robot, the floor), and -1 when it hit nothing. This gives the image of ``segmentation="objects"``
(a second GL pass drawing only the objects) for the price of one compiled loop over the pixels (~20 µs
against ~0.3-0.6 ms for the pass in llvmpipe at 64x64).

Tolerance: the rasteriser draws round primitives as inscribed polygons (``numslices`` facets around,
``numstacks`` bands over a sphere), whose faces lie inside the analytic surface by at most
``r (1 - cos(pi / n))``; a point counts as on a geom when its signed distance is in
``[-(that slack) - tol, tol]``. Of several candidates, the smallest |distance| wins (geoms in contact).

Written by hand (numba) because it runs every env step on every pixel; a vectorised numpy version costs
~0.3 ms, as much as the pass it replaces.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numba import njit

BOX, SPHERE, CAPSULE, CYLINDER = (
    int(mujoco.mjtGeom.mjGEOM_BOX),
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER),
)
SHAPES = (BOX, SPHERE, CAPSULE, CYLINDER)
TOLERANCE = 5e-4
"""Metres off a geom's (polygonised) surface that still count as on it: depth-buffer precision and contact
penetration are well below it."""


def geom_slack(model: mujoco.MjModel, geoms: np.ndarray, numslices: int, numstacks: int) -> np.ndarray:
    """How far inside its analytic surface each geom's drawn polygon may lie (0 for boxes)."""
    slack = np.zeros(len(geoms))
    around = 1.0 - math.cos(math.pi / max(numslices, 3))
    over = 1.0 - math.cos(math.pi / (2 * max(numstacks, 1)))
    for i, g in enumerate(geoms):
        kind, r = int(model.geom_type[g]), float(model.geom_size[g, 0])
        if kind == CYLINDER:
            slack[i] = r * around
        elif kind in (SPHERE, CAPSULE):
            slack[i] = r * (1.0 - (1.0 - around) * (1.0 - over))
    return slack


@njit(cache=True, inline="always", fastmath=True)
def _sdf(kind: int, x: float, y: float, z: float, s0: float, s1: float, s2: float) -> float:
    """Signed distance of a local point to a primitive of MuJoCo sizes ``s0..s2`` (negative inside)."""
    if kind == BOX:
        qx, qy, qz = abs(x) - s0, abs(y) - s1, abs(z) - s2
        outside = math.sqrt(max(qx, 0.0) ** 2 + max(qy, 0.0) ** 2 + max(qz, 0.0) ** 2)
        return outside + min(max(qx, max(qy, qz)), 0.0)
    if kind == SPHERE:
        return math.sqrt(x * x + y * y + z * z) - s0
    if kind == CAPSULE:
        zc = min(max(z, -s1), s1)
        return math.sqrt(x * x + y * y + (z - zc) ** 2) - s0
    # cylinder: radius s0, half-height s1
    qr, qz = math.sqrt(x * x + y * y) - s0, abs(z) - s1
    return math.sqrt(max(qr, 0.0) ** 2 + max(qz, 0.0) ** 2) + min(max(qr, qz), 0.0)


@njit(cache=True, fastmath=True, error_model="numpy")
def geometry_mask(
    zbuf: np.ndarray,
    near: float,
    far: float,
    K: np.ndarray,
    pose: np.ndarray,
    kinds: np.ndarray,
    pos: np.ndarray,
    mat: np.ndarray,
    size: np.ndarray,
    instance: np.ndarray,
    slack: np.ndarray,
    tol: float,
    occluder: int,
) -> np.ndarray:
    """(H, W) int32 instance ids, row 0 at the top, of a reverse-Z depth buffer ``zbuf`` as OpenGL reads it
    (row 0 at the bottom, 0 where nothing was hit). ``K`` / ``pose``: the OpenCV intrinsics and world-from-
    camera transform (``rendering.py``); ``pos`` (G, 3), ``mat`` (G, 9) row-major, ``size`` (G, 3), ``kinds``,
    ``instance`` and ``slack`` (G,): the candidate geoms."""
    H, W = zbuf.shape
    G = len(kinds)
    out = np.empty((H, W), np.int32)
    reach = np.empty(G)
    """Squared radius of each geom's bounding sphere, plus the tolerance."""
    for g in range(G):
        if kinds[g] == BOX:
            r = math.sqrt(size[g, 0] ** 2 + size[g, 1] ** 2 + size[g, 2] ** 2)
        elif kinds[g] == SPHERE:
            r = size[g, 0]
        elif kinds[g] == CAPSULE:
            r = size[g, 0] + size[g, 1]
        else:
            r = math.sqrt(size[g, 0] ** 2 + size[g, 1] ** 2)
        reach[g] = (r + tol) ** 2
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    for row in range(H):
        v = H - 1 - row
        for u in range(W):
            zb = float(zbuf[row, u])
            if zb <= 0.0:
                out[v, u] = -1
                continue
            d = near * far / (near + zb * (far - near))
            px, py = (u - cx) * d / fx, (v - cy) * d / fy
            wx = pose[0, 0] * px + pose[0, 1] * py + pose[0, 2] * d + pose[0, 3]
            wy = pose[1, 0] * px + pose[1, 1] * py + pose[1, 2] * d + pose[1, 3]
            wz = pose[2, 0] * px + pose[2, 1] * py + pose[2, 2] * d + pose[2, 3]
            label, best = occluder, 1e30
            for g in range(G):
                rx, ry, rz = wx - pos[g, 0], wy - pos[g, 1], wz - pos[g, 2]
                if rx * rx + ry * ry + rz * rz > reach[g]:  # outside the bounding sphere: not on this geom
                    continue
                lx = mat[g, 0] * rx + mat[g, 3] * ry + mat[g, 6] * rz
                ly = mat[g, 1] * rx + mat[g, 4] * ry + mat[g, 7] * rz
                lz = mat[g, 2] * rx + mat[g, 5] * ry + mat[g, 8] * rz
                s = _sdf(kinds[g], lx, ly, lz, size[g, 0], size[g, 1], size[g, 2])
                if -slack[g] - tol <= s <= tol and abs(s) < best:
                    label, best = instance[g], abs(s)
            out[v, u] = label
    return out
