"""The online scene graph of one env: initial build at reset, per-step updates, periodic refresh, tensors.

Per step: the source updates the objects the wrist camera sees (dynamic objects fully, every step) and the
end-effector node follows the kinematics. Every ``refresh_every`` steps the flagged subgraph — nodes the
moved-object detector flagged, new nodes and the end-effector — gets its boxes refit, its label embeddings
refreshed and its relations recomputed; then the flags clear. Objects out of view keep their last belief.
Two ablations (``KGConfig``): ``updates="static"`` keeps the reset's graph, ``relations.enabled=False`` drops
every edge.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from kgm3po.envs.extensions import World
from kgm3po.knowledge.boxes import Box
from kgm3po.knowledge.config import KGConfig, kg_config
from kgm3po.knowledge.embedding import make_embedder
from kgm3po.knowledge.graph import EE_KEY, EE_LABEL, Node, SceneGraph
from kgm3po.knowledge.noise import noise_preset
from kgm3po.knowledge.relations import compute_relations
from kgm3po.knowledge.sources import make_source
from kgm3po.knowledge.tensors import GraphTensors, graph_space
from kgm3po.sim.rendering import Frame

EE_HEIGHT = 0.05
EE_DEPTH = 0.025
EE_MAX_SPAN = 0.08


class OnlineGraph:
    """The ``kg`` observation extension of ``ManipulationEnv`` (``obs_mode="camera+kg"``)."""

    needs_wrist_frame = True

    def __init__(self, world: World, config: KGConfig | dict | None = None) -> None:
        self.world = world
        self.cfg = cfg = kg_config(config)
        self.noise = noise_preset(cfg.noise)
        kwargs = {"path": cfg.embedder_path} if cfg.embedder_path else {}
        self.embedder = make_embedder(cfg.embedder, **kwargs)
        self.source = make_source(cfg.source, world, cfg)
        self.keys = [EE_KEY] + [n for n in world.sim.scene.instances if n != "robot"]
        if len(self.keys) > cfg.n_max:
            raise ValueError(f"the scene has {len(self.keys)} graph nodes but n_max is {cfg.n_max}")
        self.graph = SceneGraph(cfg.n_max)
        self.tensors = GraphTensors(cfg.n_max, self.embedder.dim, cfg.seen_scale)
        self.space = graph_space(cfg.n_max, self.embedder.dim)
        self.containers = np.zeros(cfg.n_max, bool)
        self.rng = np.random.default_rng(0)
        self.objects: dict[str, Any] = {}
        self.timing = {"update_s": 0.0, "refresh_s": 0.0, "steps": 0, "reset_s": 0.0, "resets": 0}
        """Seconds spent in per-step updates, in refreshes (and tensor writing), and in reset builds."""
        self.last_frame: Frame | None = None
        """The wrist frame of the latest reset / step (what a reference graph can be fed)."""

    # ---------------------------------------------------------------- lifecycle
    def prescan(self) -> None:
        """Look through the scan views now; the next ``reset`` scans again and keeps both (a task that changes
        the scene after its scan, e.g. covers lowered onto cubes, leaves what was seen before as beliefs)."""
        self.objects = self.world.task.scene_objects(self.world.sim)
        self.source.bind_objects(self.objects)
        self.source.prescan()

    def reset(self, wrist: Frame, rng: np.random.Generator) -> None:
        t0 = time.perf_counter()
        self.last_frame = wrist
        self.rng = np.random.default_rng(rng.integers(2**63))
        self.objects = self.world.task.scene_objects(self.world.sim)
        self.source.bind_objects(self.objects)
        self.graph = SceneGraph(self.cfg.n_max)
        beliefs = self.source.reset(wrist)
        self.graph.nodes[0] = Node(EE_KEY, EE_LABEL, self._ee_box(), embedding=self.embedder.embed_text(EE_LABEL))
        for slot, key in enumerate(self.keys[1:], start=1):
            if key in beliefs:
                self.graph.nodes[slot] = self._new_node(key, beliefs[key])
        self._sync(beliefs)
        self._relabel()
        self._relations(None)
        self.tensors.write_state(self.graph, self.noise, self.rng)
        self.timing["reset_s"] += time.perf_counter() - t0
        self.timing["resets"] += 1

    def step(self, wrist: Frame) -> None:
        self.step_many([self], [wrist])

    @staticmethod
    def step_many(graphs: list[OnlineGraph], frames: list[Frame]) -> None:
        """One step of several envs' graphs (a vector env worker's), each from its wrist frame; the same result
        as stepping each alone. Phase by phase over all graphs: the per-step update (the source's beliefs, new
        nodes, the end-effector), the refresh of flagged subgraphs, the tensors (noise-free graphs in one
        block). ``timing`` books each graph an equal share of the batch's time."""
        t0 = time.perf_counter()
        refresh = []
        for kg, wrist in zip(graphs, frames, strict=True):
            kg.last_frame = wrist
            kg.graph.step += 1
            refresh.append(kg.graph.step % kg.cfg.refresh_every == 0)
            if kg.cfg.updates == "static":  # the reset's graph stays; only the gripper's own node follows the arm
                kg.graph.nodes[0].box = kg._ee_box()  # type: ignore[union-attr]
        jobs: list[list[int] | None] = [[] if r else None for r in refresh]  # the new slots of a refreshing graph
        live = [k for k, kg in enumerate(graphs) if kg.cfg.updates != "static"]
        sources = [graphs[k].source for k in live]
        step_many = getattr(type(sources[0]), "step_many", None) if sources else None
        steps = [graphs[k].graph.step for k in live]
        if step_many is not None and all(type(src) is type(sources[0]) for src in sources):
            beliefs = step_many(sources, [frames[k] for k in live], steps, [refresh[k] for k in live])
        else:
            beliefs = [src.step(frames[k], st, refresh[k]) for src, k, st in zip(sources, live, steps, strict=True)]
        for k, found in zip(live, beliefs, strict=True):
            jobs[k] = graphs[k]._apply(found, refresh[k])
        t1 = time.perf_counter()
        for kg, new in zip(graphs, jobs, strict=True):
            if new is None:
                continue
            if kg.cfg.updates == "static":
                kg._relations(np.array([0]))
            else:
                kg._refresh(new)
        clean = [kg for kg in graphs if kg.noise.clean]
        if len(clean) > 1:
            GraphTensors.write_states([kg.tensors for kg in clean], [kg.graph for kg in clean])
        for kg in graphs:
            if not kg.noise.clean or len(clean) == 1:
                kg.tensors.write_state(kg.graph, kg.noise, kg.rng)
        t2 = time.perf_counter()
        share = 1.0 / len(graphs)
        for kg in graphs:
            kg.timing["update_s"] += (t1 - t0) * share
            kg.timing["refresh_s"] += (t2 - t1) * share
            kg.timing["steps"] += 1

    def _apply(self, beliefs: dict[str, Any], refresh: bool) -> list[int] | None:
        """The source's beliefs into the graph (new nodes, boxes, flags) and the end-effector's box; returns the
        new slots when the graph refreshes this step (None: it does not)."""
        g = self.graph
        new = [s for s, k in enumerate(self.keys) if g.nodes[s] is None and k in beliefs]
        for slot in new:
            g.nodes[slot] = self._new_node(self.keys[slot], beliefs[self.keys[slot]])
        self._sync(beliefs)
        g.nodes[0].box = self._ee_box()  # type: ignore[union-attr]
        if new:
            self._relabel()
        return new if refresh or new else None

    def observation(self) -> dict[str, np.ndarray]:
        return self.tensors.observation(self.graph)

    # ---------------------------------------------------------------- internals
    def _new_node(self, key: str, belief: Any) -> Node:
        info = self.objects[key]
        return Node(key, info.label, belief.box, info.affordances, self.embedder.embed_text(info.label))

    def _sync(self, beliefs: dict[str, Any]) -> None:
        for slot, key in enumerate(self.keys[1:], start=1):
            node, belief = self.graph.nodes[slot], beliefs.get(key)
            if node is None or belief is None:
                continue
            node.box, node.visible, node.last_seen = belief.box, belief.visible, belief.last_seen
            node.moved = node.moved or belief.moved
            belief.moved = False

    def _relabel(self) -> None:
        for i, node in enumerate(self.graph.nodes):
            self.containers[i] = node is not None and "container" in node.affordances
        self.tensors.write_labels(self.graph)
        self._query_goal()

    def _query_goal(self) -> None:
        hits = self.graph.find(self.world.task.goal_target) if self.world.task.goal_target else []
        self.tensors.goal_node[...] = hits[0] if hits else -1

    def _refresh(self, new: list[int]) -> None:
        g = self.graph
        flagged = sorted({0, *new, *(i for i in g.present() if g.nodes[i].moved)})  # type: ignore[union-attr]
        for i in flagged:
            node = g.nodes[i]
            node.embedding = self.embedder.embed_text(node.label)  # type: ignore[union-attr]
        self._relations(np.array(flagged))
        for i in flagged:
            g.nodes[i].moved = False  # type: ignore[union-attr]

    def _relations(self, rows: np.ndarray | None) -> None:
        """Recompute the edges (all, or those touching ``rows``); absent slots get far-away placeholder boxes
        and their edges are cleared."""
        g = self.graph
        if not self.cfg.relations.enabled:  # the no-edges ablation: nodes only
            g.edges[...] = False
            return
        far = Box(np.array([1e3, 1e3, 1e3]), np.full(3, 1e-3))
        boxes = [n.box if n is not None else far for n in g.nodes]
        compute_relations(boxes, self.containers, self.cfg.relations, self.cfg.n_max, rows=rows, out=g.edges)
        absent = ~self.tensors.mask
        g.edges[:, absent, :] = False
        g.edges[:, :, absent] = False

    def _ee_box(self) -> Box:
        """The gripper as a box at the TCP: span = finger opening, yaw of the TCP x axis."""
        sim = self.world.sim
        site = sim.controller.site
        xmat = sim.data.site_xmat[site]
        box = Box.__new__(Box)  # per-step hot path: the values are finite by construction
        box.centre = sim.data.site_xpos[site].copy()
        box.extent = np.array([EE_DEPTH, EE_DEPTH + EE_MAX_SPAN * sim.gripper_opening(), EE_HEIGHT])
        box.yaw = float(np.arctan2(xmat[3], xmat[0]))
        return box
