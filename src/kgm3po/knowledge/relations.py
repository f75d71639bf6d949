"""Geometric relations between scene-graph nodes, from their gravity-aligned boxes.

World frame = robot base frame: x away from the robot ("in front of" = nearer the robot = smaller x), +y to
the robot's left, z up. ``edges[r, i, j]`` is True when "node i <RELATIONS[r]> node j". Directional
relations (front/behind/left/right) need both centres off each other's footprint and no support or
containment between the two. The cheap tests run over all pairs at once; footprint polygons are intersected
only for the pairs that pass the z and bounding-box prefilters. 16 nodes, all pairs: 0.3-0.45 ms (timeit on
a shared 2-vCPU Xeon VM; a table with 15 objects, or a tower of 16 differently turned cubes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kgm3po.knowledge.boxes import Box, aabb_half_extents, footprint_intersections, stack_boxes
from kgm3po.settings import unknown

RELATIONS: tuple[str, ...] = (
    "on",
    "under",
    "inside",
    "contains",
    "in_front_of",
    "behind",
    "left_of",
    "right_of",
    "near",
)
ON, UNDER, INSIDE, CONTAINS, IN_FRONT_OF, BEHIND, LEFT_OF, RIGHT_OF, NEAR = range(len(RELATIONS))


@dataclass(frozen=True)
class RelationConfig:
    """Thresholds of the relation rules (lengths in m)."""

    enabled: bool = True
    """False (the ``kg.relations=none`` ablation): the graph has nodes only, no edges."""
    on_min_overlap: float = 0.3
    """``on``: footprint overlap divided by the footprint area of the upper box must exceed this."""
    on_max_gap: float = 0.02
    """``on``: the vertical gap zmin(upper) - zmax(lower) must be at most this ..."""
    on_min_gap: float = -0.025
    """... and at least this (interpenetration tolerated: depth noise thickens perceived surfaces by ~1 cm)."""
    inside_min_fraction: float = 0.9
    """``inside``: at least this fraction of the inner box's volume must lie in the container's box."""
    front_min_separation: float = 0.02
    """``in_front_of`` / ``behind``: the centres' x must differ by more than this."""
    side_min_separation: float = 0.02
    """``left_of`` / ``right_of``: the centres' y must differ by more than this."""
    near_max_distance: float = 0.15
    """``near``: the centre distance must be below this."""


def relation_index(name: str) -> int:
    """Position of relation ``name`` in ``RELATIONS``."""
    try:
        return RELATIONS.index(name)
    except ValueError:
        raise unknown("relation", name, RELATIONS, "") from None


def compute_relations(
    boxes: Sequence[Box],
    containers: np.ndarray,
    cfg: RelationConfig,
    n_max: int | None = None,
    rows: np.ndarray | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """The bool edges ``[len(RELATIONS), n, n]`` (n = ``n_max`` or ``len(boxes)``) between the boxes.

    ``containers[i]`` says whether node i has the container affordance. Slots beyond ``len(boxes)`` get no edges.
    With ``rows`` (node indices), only the edges with i or j in ``rows`` are recomputed and written into ``out``
    (the previous edges), the rest of ``out`` is left as it is. Without, everything is computed, into ``out``
    when given. Returns the edges (``out`` when given).
    """
    n = len(boxes)
    size = n if n_max is None else int(n_max)
    if size < n:
        raise ValueError(f"{n} boxes do not fit n_max={size}")
    shape = (len(RELATIONS), size, size)
    if out is None:
        if rows is not None:
            raise ValueError("rows (an incremental update) needs out, the previous edges")
        out = np.zeros(shape, bool)
    elif out.shape != shape or out.dtype != np.bool_:
        raise ValueError(f"out must be a bool array of shape {shape}, got {out.dtype} {out.shape}")
    cont = np.asarray(containers, bool).reshape(-1)
    if len(cont) < n:
        raise ValueError(f"containers has {len(cont)} entries for {n} boxes")

    if rows is None:
        out[...] = False
        if n:
            out[:, :n, :n] = _pairwise(boxes, cont[:n], cfg, None)
        return out

    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    if len(rows) == 0:
        return out
    if rows.min() < 0 or rows.max() >= size:
        raise ValueError(f"rows must index the {size} node slots, got {rows.tolist()}")
    sel = np.zeros(size, bool)
    sel[rows] = True
    pairs = sel[:, None] | sel[None, :]
    out[:, pairs] = False
    if n:
        inner = pairs[:n, :n]
        view = out[:, :n, :n]
        view[:, inner] = _pairwise(boxes, cont[:n], cfg, inner)[:, inner]
    return out


def _pairwise(
    boxes: Sequence[Box], containers: np.ndarray, cfg: RelationConfig, active: np.ndarray | None
) -> np.ndarray:
    """[R, n, n] edges of n >= 1 boxes; only the pairs in ``active`` (all when None) are evaluated."""
    n = len(boxes)
    centres, extents, yaws = stack_boxes(boxes)
    half = aabb_half_extents(extents, yaws)
    lo_xy, hi_xy = centres[:, :2] - half, centres[:, :2] + half
    z_lo, z_hi = centres[:, 2] - 0.5 * extents[:, 2], centres[:, 2] + 0.5 * extents[:, 2]
    area = extents[:, 0] * extents[:, 1]
    volume = area * extents[:, 2]

    pair = ~np.eye(n, dtype=bool)
    if active is not None:
        pair &= active
    # [i, j] overlap of the world-axis bounds of the footprints along x, y, and of the z ranges
    x_ov = np.minimum(hi_xy[:, None, 0], hi_xy[None, :, 0]) - np.maximum(lo_xy[:, None, 0], lo_xy[None, :, 0])
    y_ov = np.minimum(hi_xy[:, None, 1], hi_xy[None, :, 1]) - np.maximum(lo_xy[:, None, 1], lo_xy[None, :, 1])
    z_ov = np.minimum(z_hi[:, None], z_hi[None, :]) - np.maximum(z_lo[:, None], z_lo[None, :])
    touch = pair & (x_ov > 0) & (y_ov > 0)
    small = np.minimum(area[:, None], area[None, :])  # an upper bound of the footprint intersection

    gap = z_lo[:, None] - z_hi[None, :]  # zmin(i) - zmax(j)
    slack = 1.0 - 1e-9  # prefilters never reject what the exact test (with its rounding) would accept
    on_cand = (
        touch & (gap >= cfg.on_min_gap) & (gap <= cfg.on_max_gap) & (small > cfg.on_min_overlap * slack * area[:, None])
    )
    in_cand = (
        touch
        & containers[None, :]
        & (volume[:, None] > 0)
        & (z_ov > 0)
        & (small * z_ov >= cfg.inside_min_fraction * slack * volume[:, None])
    )
    on = np.zeros((n, n), bool)
    inside = np.zeros((n, n), bool)
    ii, jj = np.nonzero(on_cand | in_cand)
    if len(ii):
        inter = footprint_intersections(centres, extents, yaws, ii, jj)
        on[ii, jj] = on_cand[ii, jj] & (inter > cfg.on_min_overlap * area[ii])
        with np.errstate(divide="ignore", invalid="ignore"):
            fraction = inter * z_ov[ii, jj] / volume[ii]
        inside[ii, jj] = in_cand[ii, jj] & (fraction >= cfg.inside_min_fraction)

    support = on | on.T | inside | inside.T
    # a centre over the other's footprint means "above / below", not beside: no directional relation
    c, s_ = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    d = centres[None, :, :2] - centres[:, None, :2]  # [i, j]: centre j relative to centre i
    du, dv = c * d[..., 0] + s_ * d[..., 1], c * d[..., 1] - s_ * d[..., 0]
    over = (np.abs(du) <= 0.5 * extents[:, None, 0]) & (np.abs(dv) <= 0.5 * extents[:, None, 1])
    free = pair & ~support & ~over & ~over.T
    dx = centres[None, :, 0] - centres[:, None, 0]  # x(j) - x(i)
    dy = centres[:, None, 1] - centres[None, :, 1]  # y(i) - y(j)
    front = free & (dx > cfg.front_min_separation) & (y_ov > 0)
    left = free & (dy > cfg.side_min_separation) & (x_ov > 0)
    diff = centres[:, None, :] - centres[None, :, :]
    near = pair & (np.einsum("ijk,ijk->ij", diff, diff) < cfg.near_max_distance**2)
    return np.stack([on, on.T, inside, inside.T, front, front.T, left, left.T, near])
