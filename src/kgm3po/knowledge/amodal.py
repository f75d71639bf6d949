"""Amodal completion: priors that extend perceived boxes over the parts of articulated furniture no view shows.

Fused point clouds hold only visible surfaces. For most objects that is enough (a cube seen from two sides
boxes well), but two cases stay wrong however many views are fused, because the hidden geometry is never in
sight while the furniture is closed:

- an **openable part inside a fixed container** (a drawer in its cabinet) shows only its front panel; its
  body runs back into the carcass. Prior: the part spans the container's depth along the axis it is thinnest
  on (relative to the container), from its outer face back to ``back_clearance`` before the container's far
  face. A drawer pulled out keeps that depth and moves with its front.
- a **graspable part mounted in front of an openable part** (a bar handle on its standoffs) shows its bar; the
  thin standoffs are lost to the depth-edge filter. Prior: a graspable part lying within ``mount_reach`` in
  front of an openable part's outer face, inside its width and height, reaches back to that face.

Boxes only ever grow, the completed ones take the container's yaw, and nothing else is touched. The mount
found by the second prior also tells the perception source that pulling the handle slides the drawer. The rules
read the task's affordance flags (``openable``, ``container``, ``graspable``, ``movable``), the same labels the
graph nodes carry, so they hold for any furniture a user adds with those flags.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from kgm3po.knowledge.boxes import Box, footprint_intersection


@dataclass(frozen=True)
class AmodalConfig:
    """Thresholds of the completion priors."""

    enabled: bool = True
    """Apply the priors (perception source only; ground truth needs none)."""
    host_reach: float = 0.2
    """An openable part belongs to the fixed container whose footprint, grown by this on every side, overlaps
    its own the most: a drawer pulled out by up to this much still finds its cabinet (m)."""
    flat_ratio: float = 0.5
    """Only a part thinner than this fraction of its container (along the container axis it is thinnest on)
    counts as seen from its front alone; a deeper one is mostly in view already and is left as perceived."""
    back_clearance: float = 0.02
    """An openable part ends this far before its container's far face: the back panel plus its gap (m)."""
    mount_reach: float = 0.08
    """A graspable part whose box lies within this distance in front of an openable part is mounted on it (m)."""
    mount_tolerance: float = 0.01
    """A mounted part may reach this far behind the openable part's perceived outer face (m)."""


@dataclass
class _Frame:
    """A horizontal axis of a container and the outward side of a part on it."""

    origin: np.ndarray
    axis: np.ndarray
    """(2,) unit vector, pointing out of the container through the part's outer face."""
    side: np.ndarray
    """(2,) the other horizontal axis."""
    yaw: float
    outer: float
    """Coordinate of the part's outer face along ``axis``."""


def _interval(box: Box, origin: np.ndarray, axis: np.ndarray) -> tuple[float, float]:
    proj = (box.footprint() - origin) @ axis
    return float(proj.min()), float(proj.max())


def _box(frame: _Frame, along: tuple[float, float], across: tuple[float, float], z: tuple[float, float]) -> Box:
    mid = frame.origin + frame.axis * 0.5 * (along[0] + along[1]) + frame.side * 0.5 * (across[0] + across[1])
    centre = np.array([mid[0], mid[1], 0.5 * (z[0] + z[1])])
    extent = np.array([along[1] - along[0], across[1] - across[0], z[1] - z[0]])
    return Box(centre, extent, frame.yaw)


def _complete_openable(part: Box, host: Box, cfg: AmodalConfig) -> tuple[Box, _Frame] | None:
    """The part extended back into its host along the host axis it is thinnest on (relative to the host), or
    None when it is not thin there."""
    c, s = np.cos(host.yaw), np.sin(host.yaw)
    axes = (np.array([c, s]), np.array([-s, c]))
    origin = host.centre[:2]
    ratios = [np.ptp(_interval(part, origin, u)) / max(host.extent[k], 1e-6) for k, u in enumerate(axes)]
    k = int(np.argmin(ratios))
    if ratios[k] >= cfg.flat_ratio:
        return None
    axis, side = axes[k], axes[1 - k]
    if float((part.centre[:2] - origin) @ axis) < 0:
        axis = -axis
    lo, hi = _interval(part, origin, axis)
    depth = host.extent[k] - cfg.back_clearance
    along = (min(lo, hi - depth), hi)  # outer face at hi; the body runs inward by the host's depth
    frame = _Frame(origin, axis, side, host.yaw if k == 0 else host.yaw + 0.5 * np.pi, hi)
    return _box(frame, along, _interval(part, origin, side), part.z_range), frame


def _mounted(part: Box, base: Box, frame: _Frame, cfg: AmodalConfig) -> Box | None:
    """``part`` extended back to ``base``'s outer face when it is mounted there (in front of the face, within
    ``mount_reach``, its centre inside the face's width and height), else None."""
    lo, hi = _interval(part, frame.origin, frame.axis)
    if lo < frame.outer - cfg.mount_tolerance or lo > frame.outer + cfg.mount_reach:
        return None
    across = _interval(part, frame.origin, frame.side)
    b0, b1 = _interval(base, frame.origin, frame.side)
    z0, z1 = base.z_range
    if not (b0 <= 0.5 * (across[0] + across[1]) <= b1 and z0 <= part.centre[2] <= z1):
        return None
    return _box(frame, (frame.outer, max(hi, frame.outer)), across, part.z_range)


def _grown(box: Box, margin: float) -> Box:
    return Box(box.centre, box.extent + np.array([2 * margin, 2 * margin, 0.0]), box.yaw)


def complete(
    boxes: Mapping[str, Box],
    affordances: Mapping[str, Any],
    cfg: AmodalConfig,
    mounts: dict[str, tuple[str, np.ndarray]] | None = None,
) -> dict[str, Box]:
    """Completed boxes of the objects a prior applies to (instance name -> new box); the rest are left out.

    ``affordances``: instance name -> set of affordance flags. ``mounts``, when given, receives each mounted
    part's base and the base's slide axis: ``part -> (openable part, (3,) horizontal unit vector)``.
    """
    if not cfg.enabled:
        return {}
    flags = {n: affordances.get(n, frozenset()) for n in boxes}
    hosts = [n for n in boxes if "container" in flags[n] and "movable" not in flags[n]]
    out: dict[str, Box] = {}
    for name in (n for n in boxes if "openable" in flags[n]):
        overlaps = [(footprint_intersection(boxes[name], _grown(boxes[h], cfg.host_reach)), h) for h in hosts]
        area, host = max(overlaps, default=(0.0, None))
        if host is None or area <= 0.0:
            continue
        done = _complete_openable(boxes[name], boxes[host], cfg)
        if done is None:
            continue
        out[name], frame = done
        for other in boxes:
            f = flags[other]
            if "graspable" in f and not f & {"openable", "container"} and other not in out:
                mounted = _mounted(boxes[other], out[name], frame, cfg)
                if mounted is not None:
                    out[other] = mounted
                    if mounts is not None:
                        mounts[other] = (name, np.array([frame.axis[0], frame.axis[1], 0.0]))
    return out
