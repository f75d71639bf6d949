"""Perception from RGB-D + instance masks: per-object point clouds fused across views and steps (BBQ-style).

The simulator's instance masks play the detector. For every view: drop background, occluder (robot) and
depth-edge pixels, back-project the rest with the camera's intrinsics and pose, split by instance id,
voxel-downsample (one point per 1 cm voxel) and add the points of voxels not yet filled to that object's
cloud. Static objects are fused at reset and at refresh steps; boxes are refit when a cloud changed.

Dynamic objects (``movable`` affordance) are tracked every step by a moved-object detector:
- *centre moved*: the fresh points of the object are aligned to its stored cloud by a translation-only ICP
  (skipped when they already lie on it); an offset above ``move_threshold`` that explains the fresh points
  flags the object and shifts its cloud (a rigid-translation update); when the object jumped beyond the
  ICP's reach, the offset is taken between the tops of the fresh and stored extents (not for a small patch of
  a large object, which would align anywhere along its face);
- *seen through*: stored points that project onto pixels whose observed depth lies clearly behind them are
  free space now; they are deleted and the object is flagged.
- a cloud that lost most of its points so (the object left unseen, e.g. knocked away) is *stale*: full
  fusion adds nothing to it until the tracker finds the object again, so two positions never mix.

A detection without an instance id (a user's own detector) is associated with an existing object by 3-D box
overlap plus label-embedding similarity (``associate``), or starts a new object.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kgm3po.knowledge.boxes import Box, box_iou, fit_box
from kgm3po.knowledge.kernels import (
    BITS,
    OFFSET,
    gather_fresh,
    gather_fresh_many,
    id_counts,
    id_counts_many,
    median_nn_runs,
    offset_candidates,
    see_through_many,
)


@dataclass(frozen=True)
class PerceptionConfig:
    """Thresholds of the point-cloud front end."""

    voxel: float = 0.01
    """Voxel edge for downsampling and fusion (m)."""
    edge_relative: float = 0.03
    """A pixel is a depth edge when a 4-neighbour's depth differs by more than this fraction of its depth ..."""
    edge_planar: float = 0.015
    """... unless the inverse depth across its two neighbours on that axis is affine within this fraction (a
    slanted plane, e.g. a closed drawer's front seen from the side; 0: no exception). 0.03 kept more of the
    cubes' silhouettes (pick-cube in_front_of precision 0.93 -> 0.89); BENCHMARKS.md has the sweep."""
    slender_points: int = 30
    """An object whose cloud holds fewer points than this and that has fewer than ``slender_pixels`` edge-free
    pixels in a view keeps its pixels on the near side of depth edges too: a bar one or two pixels wide (a
    handle) has no others. Everything else loses them, as their depth can mix with the background's in the
    renderer's resolved buffer (keeping them for every object inflated cube boxes by ~1 cm) ..."""
    slender_pixels: int = 1
    """... (see ``slender_points``)."""
    max_depth: float = 3.0
    """Pixels farther than this (m) are ignored (background)."""
    min_pixels: int = 4
    """Pixels an object needs in a view to count as seen."""
    max_pixels: int = 600
    """Objects covering more pixels than this in a view (the table) are fused from every other row and column."""
    move_threshold: float = 0.01
    """Centre displacement that flags an object as moved (m)."""
    see_through_margin: float = 0.02
    """A stored point is free space when the observed depth exceeds its depth by this (m) + 2 % of depth."""
    agree_tolerance: float = 0.015
    """A stored point is seen again when the observed depth is within this (m) of its depth."""
    stale_share: float = 0.5
    """A cloud that loses at least this share of its points to one see-through trim (the object left them,
    unseen) is stale until found again: full fusion adds nothing to it meanwhile (``ObjectCloud.stale``)."""
    track_gate: float = 0.01
    """The moved test runs when the fresh points' median distance to the stored cloud exceeds this (m). A
    smaller gate tracks a pulled drawer more often but runs the ICP on resting objects nearly every step; a
    held handle drags its drawer instead (``hold_*``)."""
    extents_slack: float = 0.06
    """The extents shift is not tried when the stored cloud spans more than this (m) beyond the fresh points
    in both x and y: a small patch of a large face slides along it with no residual."""
    min_points: int = 3
    """Fresh points needed for the moved test, and seen-through points needed to trim a cloud."""
    icp_iterations: int = 3
    """Translation-only ICP iterations of the moved test."""
    hold_margin: float = 0.015
    """A movable object is held while the tool point lies inside its box grown by this (m) ..."""
    hold_blocked: float = 0.15
    """... and the fingers are blocked: the measured opening (0 closed, 1 open) exceeds the commanded one by
    this ..."""
    hold_settled: float = 0.05
    """... and, to start holding, settled: the opening changed by less than this since the previous step (an
    object already held stays held while the fingers tighten as it slips). A held object follows the tool
    point's translation before the visual tracker refines it."""
    associate_iou: float = 0.1
    """Id-less detections: minimum 3-D IoU with an existing object's box."""
    associate_similarity: float = 0.8
    """Id-less detections: minimum cosine similarity of the label embeddings."""


@dataclass
class View:
    """One camera image prepared for fusion."""

    depth: np.ndarray
    """(H, W) float32 metres along the optical axis."""
    segmentation: np.ndarray
    """(H, W) int32 instance ids (-1 background)."""
    K: np.ndarray
    """OpenCV intrinsics."""
    pose: np.ndarray
    """World-from-camera 4x4 (OpenCV frame)."""


def voxel_keys(points: np.ndarray, voxel: float) -> np.ndarray:
    """One int64 key per point's voxel."""
    q = np.floor(points / voxel).astype(np.int64) + OFFSET
    return (q[:, 0] << (2 * BITS)) | (q[:, 1] << BITS) | q[:, 2]


def downsample(points: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """(sorted unique keys, one point per voxel)."""
    keys, first = np.unique(voxel_keys(points, voxel), return_index=True)
    return keys, points[first]


@dataclass
class ObjectCloud:
    """The fused points of one object, one per voxel (keys kept sorted)."""

    keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    version: int = 0
    """Bumped on every change."""
    fitted: int = -1
    """Version the belief box was last fitted at (-1: never)."""
    fitted_size: int = 0
    shifted: bool = False
    """Moved or trimmed since the last fit."""
    stale: bool = False
    """Mostly seen through (the object left, e.g. knocked away out of view) and not found again yet: full
    fusion adds no points to it until the tracker relocates it or a fresh view lies on what is left, so that
    points of two positions never mix."""

    def __len__(self) -> int:
        return len(self.keys)

    def add(self, keys: np.ndarray, points: np.ndarray) -> int:
        """Add downsampled points in voxels not yet filled; returns how many were new."""
        if len(self.keys):
            pos = np.searchsorted(self.keys, keys).clip(max=len(self.keys) - 1)
            new = self.keys[pos] != keys
            keys, points = keys[new], points[new]
        if not len(keys):
            return 0
        all_keys = np.concatenate([self.keys, keys])
        order = np.argsort(all_keys, kind="stable")
        self.keys, self.points = all_keys[order], np.concatenate([self.points, points])[order]
        self.version += 1
        return len(keys)

    def keep(self, mask: np.ndarray) -> None:
        self.keys, self.points = self.keys[mask], self.points[mask]
        self.version += 1

    def translate(self, offset: np.ndarray, voxel: float) -> None:
        self.keys, self.points = downsample(self.points + offset, voxel)
        self.version += 1

    def needs_fit(self, growth: float = 0.05) -> bool:
        """Changed since the last fit by a move / trim, or grown by more than ``growth``."""
        if self.fitted < 0:
            return True
        if self.version == self.fitted:
            return False
        return self.shifted or len(self) > (1.0 + growth) * self.fitted_size

    def box(self) -> Box:
        self.fitted, self.fitted_size, self.shifted = self.version, len(self), False
        return fit_box(self.points)


@dataclass
class Fused:
    """What one ``observe`` / ``track`` call found."""

    pixels: dict[int, int]
    """Instance id -> labelled pixels in this view."""
    moved: set[int] = field(default_factory=set)
    """Instances flagged by the moved-object detector."""
    offsets: dict[int, np.ndarray] = field(default_factory=dict)
    """Rigid offsets applied to moved clouds."""


class PointFusion:
    """Per-instance clouds, updated view by view."""

    def __init__(self, cfg: PerceptionConfig, ignore: tuple[int, ...] = ()) -> None:
        self.cfg = cfg
        self.ignore = ignore
        self.clouds: dict[int, ObjectCloud] = {}
        self._packed: tuple[tuple, np.ndarray, np.ndarray] | None = None

    def clear(self) -> None:
        self.clouds.clear()
        self._packed = None

    def _select(
        self, view: View, ids: set[int] | None, large: set[int] | None = None
    ) -> tuple[dict[int, int], np.ndarray | None, np.ndarray, np.ndarray | None]:
        """Pixel counts of every instance in ``view``, and which ids the point gathering keeps, as flags
        indexed by id + 1: ``want`` (None: none), ``thin`` (every other row and column), ``loose`` (None: none;
        pixels on the near side of a depth edge kept, see ``slender_points``). ``ids``: None for every instance
        but the ignored ones; ``large``: see ``observe``."""
        cfg = self.cfg
        counts = id_counts(view.segmentation.ravel())
        pixels = {i - 1: int(c) for i, c in enumerate(counts) if c and i > 0}
        wanted = {i for i, c in pixels.items() if c >= cfg.min_pixels and i not in self.ignore}
        if ids is not None:
            wanted &= ids
        if large is not None:
            wanted = {i for i in wanted if pixels[i] <= cfg.max_pixels or i in large}
        if not wanted:
            return pixels, None, np.zeros(0, bool), None
        want = np.zeros(len(counts), bool)
        want[[i + 1 for i in wanted]] = True
        thin = np.zeros(len(counts), bool)
        thin[[i + 1 for i in wanted if pixels[i] > cfg.max_pixels]] = True
        small = [i + 1 for i in wanted if len(self.clouds.get(i, ())) < cfg.slender_points]
        loose = None  # usually every cloud is established: the kernel then skips its counting pass
        if small:
            loose = np.zeros(len(counts), bool)
            loose[small] = True
        return pixels, want, thin, loose

    def _fresh(
        self, view: View, ids: set[int] | None, large: set[int] | None = None
    ) -> tuple[dict[int, int], np.ndarray, np.ndarray, np.ndarray]:
        """Pixel counts of every instance, and the downsampled fresh points (owner ids, points, voxel keys) of
        the ids ``_select`` keeps, edge pixels dropped."""
        cfg = self.cfg
        pixels, want, thin, loose = self._select(view, ids, large)
        if want is None:
            return pixels, np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64)
        h, w = view.depth.shape
        return (
            pixels,
            *gather_fresh(
                view.segmentation.ravel(),
                view.depth.ravel(),
                view.K,
                view.pose[:3, :3],
                view.pose[:3, 3],
                want,
                thin,
                w,
                h,
                cfg.edge_relative,
                cfg.max_depth,
                cfg.voxel,
                loose,
                cfg.slender_pixels,
                cfg.edge_planar,
            ),
        )

    # ---------------------------------------------------------------- full fusion (reset, refresh)
    def observe(self, view: View, ids: set[int] | None = None, large: set[int] | None = None) -> Fused:
        """Add the points of ``ids`` (None: all) seen in this view to their clouds (new voxels only).
        ``large``, when given, skips objects covering more than ``max_pixels`` (the table: built from the scans)
        except its members (movable objects close to the camera, e.g. a drawer's front)."""
        pixels, owner, pts, keys = self._fresh(view, ids, large)
        if not len(owner):
            return Fused(pixels)
        starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
        for s, e in zip(starts, np.r_[starts[1:], len(owner)], strict=True):
            cloud = self.clouds.setdefault(int(owner[s]), ObjectCloud())
            if not cloud.stale:
                cloud.add(keys[s:e], pts[s:e])
        return Fused(pixels)

    # ---------------------------------------------------------------- per-step tracking
    def shift(self, i: int, offset: np.ndarray) -> None:
        """Translate object ``i``'s cloud (a motion known from elsewhere, e.g. carried by the gripper)."""
        cloud = self.clouds.get(i)
        if cloud is not None and len(cloud):
            cloud.translate(offset, self.cfg.voxel)
            cloud.shifted = True

    def _pack(self, ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Points of the clouds of ``ids`` end to end and where each starts (``len(ids) + 1`` offsets), cached
        until one of them changes."""
        key = tuple((i, self.clouds[i].version) for i in ids)
        if self._packed is None or self._packed[0] != key:
            pts = [self.clouds[i].points for i in ids]
            starts = np.zeros(len(ids) + 1, np.int64)
            starts[1:] = np.cumsum([len(p) for p in pts])
            self._packed = (key, np.concatenate(pts) if pts else np.zeros((0, 3)), starts)
        return self._packed[1], self._packed[2]

    def track(self, view: View, ids: set[int], carried: frozenset[int] = frozenset()) -> Fused:
        """Moved-object detection for the clouds of ``ids`` against one view (see the module docstring);
        moved clouds are shifted and get the fresh points. ``carried``: objects whose motion this step is known
        from elsewhere (held, ``shift``); a trim never makes them stale. This runs every step."""
        return PointFusion.track_many([self], [view], [ids], [carried])[0]

    @staticmethod
    def track_many(
        fusions: list[PointFusion], views: list[View], ids: list[set[int]], carried: list[frozenset[int]]
    ) -> list[Fused]:
        """``track`` of several envs' fusions, each against its own view (all of one image size): each kernel
        (point gathering, the see-through test, the nearest-neighbour medians) runs once over all of them."""
        if len({v.depth.shape for v in views}) != 1:
            raise ValueError(f"track_many needs views of one size, got {sorted({v.depth.shape for v in views})}")
        cfg = fusions[0].cfg
        h, w = views[0].depth.shape
        seg = np.stack([v.segmentation.ravel() for v in views])
        counts = id_counts_many(seg)  # (envs, top + 2): pixels per instance id + 1
        want, thin, loose = PointFusion._track_flags(fusions, counts, ids)
        depth = np.stack([v.depth.ravel() for v in views])
        K = np.array([v.K for v in views])
        pose = np.array([v.pose for v in views])
        R, t = np.ascontiguousarray(pose[:, :3, :3]), np.ascontiguousarray(pose[:, :3, 3])
        fresh_at, owner, fresh, keys = gather_fresh_many(
            seg, depth, K, R, t, want, thin, loose, loose.any(axis=1), w, h, cfg.edge_relative, cfg.max_depth,
            cfg.voxel, cfg.slender_pixels, cfg.edge_planar,
        )  # fmt: skip
        tracked = [sorted(i for i in own if len(f.clouds.get(i, ()))) for f, own in zip(fusions, ids, strict=True)]
        packs = [f._pack(tr) for f, tr in zip(fusions, tracked, strict=True)]
        stored = np.concatenate([pts for pts, _ in packs])
        stored_at = np.zeros(len(packs) + 1, np.int64)  # where each env's stored points start
        stored_at[1:] = np.cumsum([len(pts) for pts, _ in packs])
        gone = see_through_many(
            stored, stored_at, depth, K, R, t, w, h, cfg.see_through_margin, cfg.edge_relative, cfg.max_depth
        )
        # one run per tracked (env, id): its fresh points (owners are sorted within each env's block) and its
        # stored points, found for all envs at once through (env << 32 | id) keys
        run_env = np.repeat(np.arange(len(views)), [len(tr) for tr in tracked])
        run_id = np.array([i for tr in tracked for i in tr], np.int64)
        point_key = (np.repeat(np.arange(len(views)), np.diff(fresh_at)) << 32) | owner
        run_key = (run_env << 32) | run_id
        lo, hi = np.searchsorted(point_key, run_key, "left"), np.searchsorted(point_key, run_key, "right")
        slo = np.concatenate([stored_at[e] + starts[:-1] for e, (_, starts) in enumerate(packs)])
        shi = np.concatenate([stored_at[e] + starts[1:] for e, (_, starts) in enumerate(packs)])
        d0, n_fresh = median_nn_runs(fresh, lo, hi, stored, slo, shi)
        seen_through = np.zeros(len(gone) + 1, np.int64)
        np.cumsum(gone, out=seen_through[1:])
        n_gone = seen_through[shi] - seen_through[slo]
        # a run decides (``_decide``) when it may have moved or was seen through; the rest at most lie where
        # they are stored (no longer stale when seen again)
        again = n_fresh >= cfg.min_points
        decide = (again & (d0 > cfg.track_gate)) | (n_gone >= cfg.min_points)
        out = [Fused({i - 1: c for i, c in enumerate(row) if c and i > 0}) for row in counts.tolist()]
        for k in np.flatnonzero(decide | again).tolist():
            e, i = int(run_env[k]), int(run_id[k])
            if not decide[k]:
                fusions[e].clouds[i].stale = False
                continue
            a, b, sa, sb = lo[k], hi[k], slo[k], shi[k]
            fusions[e]._decide(i, fresh[a:b], keys[a:b], float(d0[k]), int(n_fresh[k]), gone[sa:sb],
                               i in carried[e], out[e])  # fmt: skip
        return out

    @staticmethod
    def _track_flags(
        fusions: list[PointFusion], counts: np.ndarray, ids: list[set[int]]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``_select``'s flags for tracking, of several envs at once from their pixel counts (row e: env e, indexed
        by id + 1): ``want``, ``thin`` and ``loose`` as (envs, top + 2) arrays (a row of ``loose`` without any
        flag set: that env has none)."""
        cfg = fusions[0].cfg
        pixels = counts[:, 1:]
        member, small = [], []  # (env, id) tracked and not ignored; those of them whose cloud is small
        for e, (fusion, own) in enumerate(zip(fusions, ids, strict=True)):
            for i in own:
                if i < pixels.shape[1] and i not in fusion.ignore:
                    member.append((e, i))
                    if len(fusion.clouds.get(i, ())) < cfg.slender_points:
                        small.append((e, i))
        flags = np.zeros((3, *counts.shape), bool)
        if member:
            e, i = np.array(member).T
            flags[0, e, i + 1] = pixels[e, i] >= cfg.min_pixels
            flags[1, e, i + 1] = flags[0, e, i + 1] & (pixels[e, i] > cfg.max_pixels)
        if small:
            e, i = np.array(small).T
            flags[2, e, i + 1] = flags[0, e, i + 1]
        return flags[0], flags[1], flags[2]

    def _decide(
        self,
        i: int,
        fresh: np.ndarray,
        keys: np.ndarray,
        d0: float,
        n_fresh: int,
        gone: np.ndarray,
        carried: bool,
        out: Fused,
    ) -> None:
        """The moved test's outcome for tracked cloud ``i`` given its fresh points (and voxel keys), their median
        distance ``d0`` to the stored cloud and the mask of its stored points seen through: shifted (and
        added to) by a found offset, or trimmed, or left; ``out`` collects what moved."""
        cfg = self.cfg
        cloud = self.clouds[i]
        offset = None
        if n_fresh >= cfg.min_points and d0 > cfg.track_gate:  # not lying on the stored cloud: moved?
            offset = self._offset(i, fresh, d0, gone)
        elif n_fresh >= cfg.min_points:  # seen again where it is stored
            cloud.stale = False
        if offset is not None:
            cloud.translate(offset, cfg.voxel)
            cloud.add(keys, fresh)
            cloud.shifted, cloud.stale = True, False
            out.offsets[i] = offset
            out.moved.add(i)
        elif gone.sum() >= cfg.min_points:
            lost = gone.sum() >= cfg.stale_share * len(cloud)
            cloud.keep(~gone)
            cloud.shifted = True
            cloud.stale = cloud.stale or (lost and not carried)
            out.moved.add(i)

    def _offset(self, i: int, fresh: np.ndarray, d0: float, gone: np.ndarray) -> np.ndarray | None:
        """Rigid offset of object ``i`` if the fresh points say it moved, else None.

        Called when the fresh points do not lie on the stored cloud (median nearest-neighbour distance ``d0``
        above a voxel; within it the object stayed). Two translations are tried: a translation-only ICP
        (nearest neighbours in the cloud; good along surface normals, e.g. a drawer sliding out) and the
        shift between the fresh and stored extents (x-y centres and tops; good for small objects seen from
        above sliding on the table, where ICP slides poorly). The better-aligning one counts when it exceeds
        ``move_threshold`` and at least halves the residual; when neither explains the view but the object
        is seen clear of where it was stored (its stored points seen through, or its bounds apart), the
        extents shift counts.
        """
        cfg = self.cfg
        stored = self.clouds[i].points
        icp, extents, r_icp, r_extents, lo, hi, flo, fhi = offset_candidates(fresh, stored, cfg.icp_iterations)
        residual = [float(r_icp), float(r_extents)]
        if np.all((hi[:2] - lo[:2]) - (fhi[:2] - flo[:2]) > cfg.extents_slack):
            residual[1] = np.inf  # a patch of a face aligns anywhere along it: no extents shift
        best = int(np.argmin(residual))
        offset = (icp, extents)[best]
        if np.linalg.norm(offset) <= cfg.move_threshold:
            return None
        if residual[best] <= 0.5 * d0 and residual[best] <= cfg.agree_tolerance:
            return offset
        apart = np.max(np.maximum(flo - hi, lo - fhi)) > cfg.move_threshold
        return extents if apart or gone.sum() >= cfg.min_points else None

    # ---------------------------------------------------------------- id-less detections
    def associate(
        self,
        points: np.ndarray,
        embedding: np.ndarray,
        embeddings: dict[int, np.ndarray],
        new_id: int,
    ) -> int:
        """Merge a detection without an instance id into the best-matching object (3-D IoU with its box above
        ``associate_iou`` and label-embedding cosine above ``associate_similarity``; highest IoU x similarity
        wins) or into a new object ``new_id``; returns the id used."""
        cfg = self.cfg
        box = fit_box(points)
        best, score = new_id, 0.0
        for i, cloud in self.clouds.items():
            if not len(cloud) or i not in embeddings:
                continue
            iou = box_iou(box, cloud.box())
            sim = float(np.dot(embedding, embeddings[i]))
            if iou >= cfg.associate_iou and sim >= cfg.associate_similarity and iou * sim > score:
                best, score = i, iou * sim
        keys, pts = downsample(points, cfg.voxel)
        self.clouds.setdefault(best, ObjectCloud()).add(keys, pts)
        return best
