"""Compiled inner loops of the per-step perception update (numba, cached on disk after the first call).

Written by hand because they run every env step on a 64x64 view and numpy's per-call overhead (~2 us per
operation on small arrays) dominated: gathering the fresh points of the tracked objects, the see-through
test of stored points, and nearest-neighbour queries for the moved-object test.
"""

from __future__ import annotations

import numpy as np
from numba import njit

BITS = 19
"""Bits per axis of a voxel key: +-2.6 km at 1 cm voxels."""
OFFSET = 1 << (BITS - 1)
ID_SHIFT = 3 * BITS
"""An instance id above the three axes keeps (id, voxel) keys in one int64."""


@njit(cache=True)
def _breaks(dn: float, di: float, thr: float, near_ok: bool) -> bool:
    """Whether a neighbour of depth ``dn`` makes a depth edge at a pixel of depth ``di`` (``near_ok``: only a
    nearer neighbour does)."""
    return dn < di - thr if near_ok else abs(dn - di) > thr


@njit(cache=True)
def _axis_edge(
    d: np.ndarray, i: int, step: int, has_prev: bool, has_next: bool, thr: float, near_ok: bool, planar: float
) -> bool:
    """Whether the two neighbours of pixel ``i`` along one image axis (``step`` 1: the row, ``w``: the column)
    make it a depth edge. A jump on both sides that keeps the inverse depth affine within ``planar`` (relative)
    is a slanted plane, not an edge: a plane's inverse depth is affine in the pixel coordinates, so a surface
    seen at a grazing angle (a drawer front from the side) has large first but vanishing second differences."""
    di = d[i]
    before = has_prev and _breaks(d[i - step], di, thr, near_ok)
    if not (before or (has_next and _breaks(d[i + step], di, thr, near_ok))):
        return False
    if near_ok or planar <= 0 or not (has_prev and has_next):
        return True
    return abs(1.0 / d[i - step] + 1.0 / d[i + step] - 2.0 / di) > planar / di


@njit(cache=True)
def _edge_free(
    d: np.ndarray, i: int, w: int, h: int, rel: float, max_depth: float, near_ok: bool = False, planar: float = 0.0
) -> bool:
    di = d[i]
    if not di < max_depth:
        return False
    thr = rel * di
    u = i % w
    if _axis_edge(d, i, 1, u > 0, u < w - 1, thr, near_ok, planar):
        return False
    return not _axis_edge(d, i, w, i >= w, i + w < w * h, thr, near_ok, planar)


@njit(cache=True)
def id_counts(seg: np.ndarray) -> np.ndarray:
    """``np.bincount(seg + 1)`` of an instance mask (ids >= -1, -1 background), without its checks and copy:
    on a 64x64 view it cost ~13 us, as much as the point gathering."""
    top = -1
    for i in range(seg.shape[0]):
        if seg[i] < -1:
            raise ValueError("instance ids must be >= -1")
        if seg[i] > top:
            top = seg[i]
    out = np.zeros(top + 2, np.int64)
    for i in range(seg.shape[0]):
        out[seg[i] + 1] += 1
    return out


@njit(cache=True)
def id_counts_many(seg: np.ndarray) -> np.ndarray:
    """``id_counts`` of several masks at once (row e: mask e), every row as wide as the widest: (E, top + 2)."""
    top = -1
    for e in range(seg.shape[0]):
        for i in range(seg.shape[1]):
            if seg[e, i] < -1:
                raise ValueError("instance ids must be >= -1")
            if seg[e, i] > top:
                top = seg[e, i]
    out = np.zeros((seg.shape[0], top + 2), np.int64)
    for e in range(seg.shape[0]):
        for i in range(seg.shape[1]):
            out[e, seg[e, i] + 1] += 1
    return out


@njit(cache=True)
def _gather_into(
    seg: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    want: np.ndarray,
    thin: np.ndarray,
    loose: np.ndarray,
    use_loose: bool,
    w: int,
    h: int,
    rel: float,
    max_depth: float,
    voxel: float,
    slender: int,
    planar: float,
    owner: np.ndarray,
    pts: np.ndarray,
    keys: np.ndarray,
    start: int,
) -> int:
    """One view's fresh points written from row ``start`` of ``owner`` / ``pts`` / ``keys``, one per (owner,
    voxel), sorted by owner, then voxel key; returns the row after the last. See ``gather_fresh``."""
    n = seg.shape[0]
    near = np.zeros(want.shape[0], np.bool_)
    if use_loose:
        count = np.zeros(want.shape[0], np.int64)
        for i in range(n):
            s = seg[i] + 1
            if s > 0 and s < want.shape[0] and loose[s] and _edge_free(depth, i, w, h, rel, max_depth, False, planar):
                count[s] += 1
        for s in range(want.shape[0]):
            near[s] = loose[s] and count[s] < slender
    fx, fy, cx0, cy0 = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    k = start
    for i in range(n):
        s = seg[i] + 1
        if s <= 0 or s >= want.shape[0] or not want[s]:
            continue
        u, v = i % w, i // w
        if thin[s] and (u % 2 or v % 2):
            continue
        if not _edge_free(depth, i, w, h, rel, max_depth, near[s], planar):
            continue
        d = depth[i]
        cx, cy, cz = (u - cx0) / fx * d, (v - cy0) / fy * d, d  # the pixel's unit-depth ray times its depth
        for a in range(3):
            pts[k, a] = R[a, 0] * cx + R[a, 1] * cy + R[a, 2] * cz + t[a]
        key = np.int64(s - 1) << ID_SHIFT
        for a in range(3):
            q = np.int64(np.floor(pts[k, a] / voxel)) + OFFSET
            key |= q << (BITS * (2 - a))
        keys[k] = key
        owner[k] = s - 1
        k += 1
    order = np.argsort(keys[start:k], kind="mergesort")
    sel = np.empty(k - start, np.int64)
    m = 0
    for j in range(k - start):
        if j == 0 or keys[start + order[j]] != keys[start + order[j - 1]]:
            sel[m] = start + order[j]
            m += 1
    sel = sel[:m]
    kept_owner, kept_pts, kept_keys = owner[sel], pts[sel], keys[sel] & ((np.int64(1) << ID_SHIFT) - 1)
    owner[start : start + m], pts[start : start + m], keys[start : start + m] = kept_owner, kept_pts, kept_keys
    return start + m


@njit(cache=True)
def gather_fresh(
    seg: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    want: np.ndarray,
    thin: np.ndarray,
    w: int,
    h: int,
    rel: float,
    max_depth: float,
    voxel: float,
    loose: np.ndarray | None = None,
    slender: int = 0,
    planar: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Owner ids, world points and voxel keys, one per (owner, voxel), of the edge-free pixels whose id
    ``want``s them (``want`` / ``thin`` are indexed by id + 1; ``thin`` ids keep only even rows and columns),
    sorted by owner, then voxel key; ``K`` the view's intrinsics, ``R`` / ``t`` its world-from-camera pose.
    ``loose`` ids (indexed like ``want``) with fewer than ``slender`` edge-free pixels in this view also keep
    their pixels on the near side of a depth edge. ``planar``: see ``_axis_edge``."""
    n = seg.shape[0]
    owner = np.empty(n, np.int64)
    pts = np.empty((n, 3))
    keys = np.empty(n, np.int64)
    use_loose = loose is not None
    flags = loose if loose is not None else want
    m = _gather_into(
        seg, depth, K, R, t, want, thin, flags, use_loose, w, h, rel, max_depth, voxel, slender, planar,
        owner, pts, keys, 0,
    )  # fmt: skip
    return owner[:m], pts[:m], keys[:m]


@njit(cache=True)
def gather_fresh_many(
    seg: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    want: np.ndarray,
    thin: np.ndarray,
    loose: np.ndarray,
    use_loose: np.ndarray,
    w: int,
    h: int,
    rel: float,
    max_depth: float,
    voxel: float,
    slender: int,
    planar: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``gather_fresh`` of several views at once (row e of every argument: view e; ``use_loose[e]``: whether
    ``loose[e]`` applies); returns (view starts (E + 1,), owners, points, keys), view by view."""
    views, n = seg.shape
    owner = np.empty(views * n, np.int64)
    pts = np.empty((views * n, 3))
    keys = np.empty(views * n, np.int64)
    starts = np.zeros(views + 1, np.int64)
    for e in range(views):
        starts[e + 1] = _gather_into(
            seg[e], depth[e], K[e], R[e], t[e], want[e], thin[e], loose[e], use_loose[e], w, h, rel, max_depth,
            voxel, slender, planar, owner, pts, keys, starts[e],
        )  # fmt: skip
    m = starts[views]
    return starts, owner[:m], pts[:m], keys[:m]


@njit(cache=True)
def _behind(
    pts: np.ndarray,
    j: int,
    depth: np.ndarray,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    w: int,
    h: int,
    margin: float,
    rel: float,
    max_depth: float,
) -> bool:
    """Whether stored point ``j`` projects onto an edge-free pixel whose depth lies clearly behind it."""
    dx, dy, dz = pts[j, 0] - t[0], pts[j, 1] - t[1], pts[j, 2] - t[2]
    x = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
    y = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
    z = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
    if z <= 1e-3:
        return False
    u = int(np.rint(K[0, 0] * x / z + K[0, 2]))
    v = int(np.rint(K[1, 1] * y / z + K[1, 2]))
    if u < 0 or u >= w or v < 0 or v >= h:
        return False
    i = v * w + u
    return _edge_free(depth, i, w, h, rel, max_depth) and depth[i] > z + margin + 0.02 * z


@njit(cache=True)
def see_through_many(
    pts: np.ndarray,
    starts: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    w: int,
    h: int,
    margin: float,
    rel: float,
    max_depth: float,
) -> np.ndarray:
    """Stored points that project onto edge-free pixels whose depth lies clearly behind them (free space
    now), of several views: points ``starts[e]:starts[e + 1]`` against view e (row e of ``depth`` / ``K`` /
    ``R`` / ``t``)."""
    out = np.zeros(pts.shape[0], np.bool_)
    for e in range(starts.shape[0] - 1):
        for j in range(starts[e], starts[e + 1]):
            out[j] = _behind(pts, j, depth[e], K[e], R[e], t[e], w, h, margin, rel, max_depth)
    return out


@njit(cache=True)
def nn_distances(query: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Brute-force nearest neighbour of each query point in ``ref`` (distances, indices)."""
    n = query.shape[0]
    dist = np.empty(n)
    idx = np.empty(n, np.int64)
    for i in range(n):
        best, arg = np.inf, 0
        for j in range(ref.shape[0]):
            d = 0.0
            for a in range(3):
                e = query[i, a] - ref[j, a]
                d += e * e
            if d < best:
                best, arg = d, j
        dist[i], idx[i] = np.sqrt(best), arg
    return dist, idx


@njit(cache=True)
def median_nn_runs(
    fresh: np.ndarray,
    fresh_lo: np.ndarray,
    fresh_hi: np.ndarray,
    stored: np.ndarray,
    stored_lo: np.ndarray,
    stored_hi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """For each owner o: the median distance from its fresh points ``fresh[fresh_lo[o]:fresh_hi[o]]`` to their
    nearest stored point ``stored[stored_lo[o]:stored_hi[o]]`` (inf when either run is empty), and its
    fresh-point count; the owners of several envs in one call."""
    k = fresh_lo.shape[0]
    med = np.full(k, np.inf)
    count = np.zeros(k, np.int64)
    for o in range(k):
        f = fresh[fresh_lo[o] : fresh_hi[o]]
        s = stored[stored_lo[o] : stored_hi[o]]
        count[o] = f.shape[0]
        if f.shape[0] and s.shape[0]:
            med[o] = np.median(nn_distances(f, s)[0])
    return med, count


@njit(cache=True)
def _column_medians(x: np.ndarray) -> np.ndarray:
    """``np.median(x, axis=0)`` of an (n, 3) array."""
    out = np.empty(3)
    for a in range(3):
        out[a] = np.median(x[:, a].copy())
    return out


@njit(cache=True)
def offset_candidates(
    fresh: np.ndarray, stored: np.ndarray, iterations: int
) -> tuple[np.ndarray, np.ndarray, float, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The two translations the moved test weighs (``PointFusion._offset``): a translation-only ICP of the fresh
    points onto the stored cloud and the shift between their extents (x-y centres and tops), each with its
    residual (median nearest-neighbour distance after the shift), and the bounds (stored lo / hi, fresh lo / hi)."""
    icp = np.zeros(3)
    for _ in range(iterations):
        query = fresh - icp
        nn = nn_distances(query, stored)[1]
        icp = icp + _column_medians(query - stored[nn])
    lo, hi = stored[0].copy(), stored[0].copy()
    for j in range(1, stored.shape[0]):
        for a in range(3):
            lo[a], hi[a] = min(lo[a], stored[j, a]), max(hi[a], stored[j, a])
    flo, fhi = fresh[0].copy(), fresh[0].copy()
    for j in range(1, fresh.shape[0]):
        for a in range(3):
            flo[a], fhi[a] = min(flo[a], fresh[j, a]), max(fhi[a], fresh[j, a])
    extents = np.empty(3)
    for a in range(2):
        extents[a] = 0.5 * (flo[a] + fhi[a] - lo[a] - hi[a])
    extents[2] = fhi[2] - hi[2]
    r_icp = np.median(nn_distances(fresh - icp, stored)[0])
    r_extents = np.median(nn_distances(fresh - extents, stored)[0])
    return icp, extents, r_icp, r_extents, lo, hi, flo, fhi
