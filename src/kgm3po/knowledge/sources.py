"""Graph sources: where the object beliefs (boxes, visibility) come from, behind one interface.

- ``perception`` (default): RGB-D + instance masks fused into per-object clouds (``perception.py``), built
  from the four scan views and the first wrist view at reset, then updated from every wrist view.
- ``ground_truth``: the same beliefs from simulator geometry (each object's geom corners, boxed by the same
  fit), visibility still from the wrist mask — the reference against which perception is measured.

Add a source by subclassing ``GraphSource`` and calling ``register_source(name, cls)``; select it with
``KGConfig(source=name)`` (``kg={"source": name}`` on the env).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import mujoco
import numpy as np

from kgm3po.envs.extensions import World
from kgm3po.knowledge.amodal import complete
from kgm3po.knowledge.boxes import Box, fit_box
from kgm3po.knowledge.perception import Fused, PointFusion, View
from kgm3po.settings import unknown
from kgm3po.sim.rendering import Frame, camera_pose, intrinsics
from kgm3po.sim.scene import SCAN_CAMERAS, WRIST_CAMERA


@dataclass
class Belief:
    """A source's current belief about one object."""

    box: Box
    visible: bool = False
    last_seen: int = -1
    moved: bool = False


class GraphSource(ABC):
    """Maintains ``beliefs`` (instance name -> Belief) for the objects of one env."""

    name: ClassVar[str]

    def __init__(self, world: World, cfg: Any) -> None:
        self.world, self.cfg = world, cfg
        scene = world.sim.scene
        self.instances: list[str] = list(scene.instances)
        self.ids = {name: i for i, name in enumerate(self.instances)}
        self.robot_id = scene.instance_id("robot")
        self.beliefs: dict[str, Belief] = {}
        self.movable: set[int] = set()
        self.affordances: dict[str, frozenset[str]] = {}
        self._intrinsics: dict[tuple[int, int, int], tuple[float, np.ndarray]] = {}
        """(camera, width, height) -> (field of view, K); the field of view is randomised per episode."""
        self._camera_ids: dict[str, int] = {}
        """Camera name -> id (a named lookup costs several microseconds, and every step asks)."""

    def bind_objects(self, objects: dict[str, Any]) -> None:
        """The task's objects for this episode (labels, affordances)."""
        self.movable = {self.ids[n] for n, info in objects.items() if "movable" in info.affordances}
        self.affordances = {n: info.affordances for n, info in objects.items()}

    def prescan(self) -> None:  # noqa: B027 - optional hook
        """Take the scan views before the task changes the scene (``OnlineGraph.prescan``)."""

    @abstractmethod
    def reset(self, wrist: Frame) -> dict[str, Belief]:
        """Initial beliefs at step 0 (``wrist``: the first wrist frame with depth and segmentation)."""

    @abstractmethod
    def step(self, wrist: Frame, step: int, refresh: bool) -> dict[str, Belief]:
        """Update from this step's wrist frame; ``refresh``: a refresh step (refit what changed)."""

    def _visibility(self, pixels: dict[int, int], step: int) -> None:
        need = self.cfg.perception.min_pixels
        for name, belief in self.beliefs.items():
            belief.visible = pixels.get(self.ids[name], 0) >= need
            if belief.visible:
                belief.last_seen = step

    def wrist_view(self, frame: Frame) -> View:
        return self.view(WRIST_CAMERA, frame)

    def view(self, camera: str, frame: Frame | None = None) -> View:
        """A fusion view of ``camera`` (rendered now unless ``frame`` is given), depth noise applied."""
        sim = self.world.sim
        cam = self._camera_ids.get(camera)
        if cam is None:
            cam = self._camera_ids[camera] = sim.model.camera(camera).id
        if frame is None:
            frame = sim.render(cam, rgb=False, depth=True, segmentation="objects")
            frame.depth = self.world.observe("depth", frame.depth)
        h, w = frame.depth.shape
        fovy = float(sim.model.cam_fovy[cam])
        cached = self._intrinsics.get((cam, w, h))
        if cached is None or cached[0] != fovy:
            cached = self._intrinsics[(cam, w, h)] = (fovy, intrinsics(sim.model, cam, w, h))
        K = cached[1]
        return View(frame.depth, frame.segmentation, K, camera_pose(sim.data, cam))


class PerceptionSource(GraphSource):
    """Beliefs from fused RGB-D point clouds, completed by the amodal priors of ``amodal.py``."""

    name = "perception"

    def __init__(self, world: World, cfg: Any) -> None:
        super().__init__(world, cfg)
        self.fusion = PointFusion(cfg.perception, ignore=(self.robot_id,))
        self.fitted: dict[str, Box] = {}
        """The box fitted to each cloud (moved with it), before completion."""
        self.tool = np.zeros(3)
        """Tool-point position at the previous step (proprioception: the arm's kinematics) ..."""
        self.opening = 1.0
        """... and the gripper opening."""
        self.mounts: dict[str, tuple[str, np.ndarray]] = {}
        """Mounted part -> (the openable part it is mounted on, that part's slide axis), from ``amodal``."""
        self.prescanned = False
        """True between ``prescan`` and the ``reset`` it precedes."""
        self.held: str | None = None
        """The object last found held while the hand moved (None: none); what a viewer shows as ``held``."""

    def prescan(self) -> None:
        self.fusion.clear()
        for cam in SCAN_CAMERAS:
            self.fusion.observe(self.view(cam))
        self.prescanned = True

    def reset(self, wrist: Frame) -> dict[str, Belief]:
        if not self.prescanned:
            self.fusion.clear()
        self.prescanned = False  # a prescan's clouds stay: what the covers now hide keeps its points
        for cam in SCAN_CAMERAS:
            self.fusion.observe(self.view(cam))
        seen = self.fusion.observe(self.wrist_view(wrist))
        self.fitted = {self.instances[i]: cloud.box() for i, cloud in sorted(self.fusion.clouds.items())}
        self.beliefs = {name: Belief(box, last_seen=0) for name, box in self.fitted.items()}
        self._complete()
        self._visibility(seen.pixels, 0)
        self.tool, self.opening = self._tool(), self.world.sim.gripper_opening()
        self.held = None
        return self.beliefs

    def _tool(self) -> np.ndarray:
        sim = self.world.sim
        return sim.data.site_xpos[sim.controller.site].copy()

    def _held(self, tool: np.ndarray) -> str | None:
        """The movable object the gripper holds, if any: the fingers are blocked (measured opening above the
        commanded one) and settled (opening steady since the last step; an object already held stays held
        while the fingers tighten on it as it slips in the grasp), and the tool point lies inside the object's
        grown box (the nearest such object)."""
        cfg = self.cfg.perception
        sim = self.world.sim
        ctl = sim.controller
        opening, previous = sim.gripper_opening(), self.opening
        self.opening = opening
        closure = _closure(sim.data.ctrl, ctl.grip_act, ctl.grip_open, ctl.grip_closed)
        if opening - (1.0 - closure) < cfg.hold_blocked:
            return None
        if abs(opening - previous) > cfg.hold_settled and self.held is None:
            return None
        best, best_d = None, np.inf
        for i in self.movable:
            name = self.instances[i]
            if name not in self.beliefs:
                continue
            box = self.beliefs[name].box
            local = box.rotation.T @ (tool - box.centre)
            d = float(np.linalg.norm(local))
            if (np.abs(local) <= 0.5 * box.extent + cfg.hold_margin).all() and d < best_d:
                best, best_d = name, d
        return best

    def _follow(self, name: str, offset: np.ndarray) -> None:
        """Move an object's belief (fitted and completed box) by ``offset``."""
        self.fitted[name] = _shifted(self.fitted[name], offset)
        self.beliefs[name].box = _shifted(self.beliefs[name].box, offset)

    def _complete(self) -> None:
        """Belief boxes = fitted boxes, extended where an amodal prior applies."""
        self.mounts.clear()
        completed = complete(self.fitted, self.affordances, self.cfg.amodal, self.mounts)
        for name, box in self.fitted.items():
            self.beliefs[name].box = completed.get(name, box)

    def step(self, wrist: Frame, step: int, refresh: bool) -> dict[str, Belief]:
        return PerceptionSource.step_many([self], [wrist], [step], [refresh])[0]

    @staticmethod
    def step_many(
        sources: list[PerceptionSource], frames: list[Frame], steps: list[int], refreshes: list[bool]
    ) -> list[dict[str, Belief]]:
        """``step`` of several envs' sources; their tracking runs as one ``PointFusion.track_many``."""
        views = [src.wrist_view(wrist) for src, wrist in zip(sources, frames, strict=True)]
        known = [src._carry() for src in sources]
        found = PointFusion.track_many([src.fusion for src in sources], views, [src.movable for src in sources], known)
        for src, view, fused, step, refresh in zip(sources, views, found, steps, refreshes, strict=True):
            src._update(view, fused, step, refresh)
        return [src.beliefs for src in sources]

    def _carry(self) -> frozenset[int]:
        """Held objects move with the hand (the tracker then refines them); returns the ids so moved."""
        tool = self._tool()
        carried = tool - self.tool
        self.tool = tool
        known: set[int] = set()
        if np.linalg.norm(carried) > 1e-4:
            held = self.held = self._held(tool - carried)
            if held is not None:
                moves = [(held, carried)]
                if held in self.mounts:  # a handle pulled: its drawer slides along its axis by as much
                    base, axis = self.mounts[held]
                    moves.append((base, axis * float(carried @ axis)))
                for name, offset in moves:
                    known.add(self.ids[name])
                    self.fusion.shift(self.ids[name], offset)
                    self._follow(name, offset)
                    self.beliefs[name].moved = True
        return frozenset(known)

    def _update(self, view: View, fused: Fused, step: int, refresh: bool) -> None:
        """The beliefs after tracking: moved objects followed at once (refit at the refresh), and at a refresh
        static objects fused too; static surfaces filling the view (the table) came from the scans."""
        for i, offset in fused.offsets.items():
            self._follow(self.instances[i], offset)
        for i in fused.moved:
            self.beliefs[self.instances[i]].moved = True
        if refresh:
            self.fusion.observe(view, large=self.movable)
            for i, cloud in self.fusion.clouds.items():
                name = self.instances[i]
                if name not in self.beliefs:
                    self.fitted[name] = cloud.box()
                    self.beliefs[name] = Belief(self.fitted[name])
                elif len(cloud) and cloud.needs_fit():
                    self.fitted[name] = cloud.box()
            self._complete()
        self._visibility(fused.pixels, step)


def _closure(ctrl: np.ndarray, act: np.ndarray, open_: np.ndarray, closed: np.ndarray) -> float:
    """The commanded closure (0 open, 1 closed), averaged over the gripper's actuators: the value of
    ``np.mean((ctrl[act] - open_) / (closed - open_))`` in plain floats (this runs every step; the numpy form cost
    ~10 us on one or two actuators)."""
    total = 0.0
    for k in range(len(act)):
        x = (float(ctrl[act[k]]) - float(open_[k])) / (float(closed[k]) - float(open_[k]))
        total = x if k == 0 else total + x
    return total / len(act)


def _shifted(box: Box, offset: np.ndarray) -> Box:
    return Box(box.centre + offset, box.extent, box.yaw)


def _geom_corners(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray) -> np.ndarray:
    """World corners of the local bounding boxes of ``geoms`` (boxes, cylinders, capsules, spheres)."""
    out = []
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    for g in geoms:
        t, s = model.geom_type[g], model.geom_size[g]
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            half = s
        elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:
            half = np.array([s[0], s[0], s[1]])
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            half = np.array([s[0], s[0], s[1] + s[0]])
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
            half = np.array([s[0]] * 3)
        else:
            half = model.geom_aabb[g, 3:]
        out.append(data.geom_xpos[g] + (signs * half) @ data.geom_xmat[g].reshape(3, 3).T)
    return np.concatenate(out)


class GroundTruthSource(GraphSource):
    """Beliefs from simulator geometry; visibility from the wrist mask."""

    name = "ground_truth"

    def __init__(self, world: World, cfg: Any) -> None:
        super().__init__(world, cfg)
        scene = world.sim.scene
        model = scene.model
        object_geoms = model.geom_group == 0
        self.geoms = {
            n: np.flatnonzero(object_geoms & (scene.geom_instance == i))
            for i, n in enumerate(self.instances)
            if n != "robot"
        }
        self._anchor: dict[str, np.ndarray] = {}

    def _box(self, name: str) -> Box:
        sim = self.world.sim
        return fit_box(_geom_corners(sim.model, sim.data, self.geoms[name]))

    def reset(self, wrist: Frame) -> dict[str, Belief]:
        self.beliefs = {n: Belief(self._box(n), last_seen=0) for n, g in self.geoms.items() if len(g)}
        self._anchor = {n: b.box.centre.copy() for n, b in self.beliefs.items()}
        self._visibility(self._pixels(wrist), 0)
        return self.beliefs

    def step(self, wrist: Frame, step: int, refresh: bool) -> dict[str, Belief]:
        for name, belief in self.beliefs.items():
            if self.ids[name] in self.movable or refresh:
                belief.box = self._box(name)
                if np.linalg.norm(belief.box.centre - self._anchor[name]) > self.cfg.perception.move_threshold:
                    belief.moved = True
                    self._anchor[name] = belief.box.centre.copy()
        self._visibility(self._pixels(wrist), step)
        return self.beliefs

    def _pixels(self, frame: Frame) -> dict[int, int]:
        seg = frame.segmentation
        counts = np.bincount(seg[seg >= 0].ravel(), minlength=len(self.instances))
        return {i: int(c) for i, c in enumerate(counts) if c}


GRAPH_SOURCES: dict[str, type[GraphSource]] = {"perception": PerceptionSource, "ground_truth": GroundTruthSource}


def register_source(name: str, cls: type[GraphSource]) -> None:
    """Make a source selectable by name."""
    GRAPH_SOURCES[name] = cls


def make_source(name: str, world: World, cfg: Any) -> GraphSource:
    if name not in GRAPH_SOURCES:
        raise unknown("graph source", name, GRAPH_SOURCES, "sources")
    return GRAPH_SOURCES[name](world, cfg)
