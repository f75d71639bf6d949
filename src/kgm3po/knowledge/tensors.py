"""Fixed-shape tensor form of a scene graph (docs/architecture.md §5): ``nodes``, ``mask``, ``edges``, ``goal_node``.

Node feature layout (``F = 19 + D`` for a D-dimensional label embedding; 403 with the default):
``centre (3) | extent (3) | rotation 6-D (first two columns of R, 6) | label embedding (D) | visible |
steps since seen / seen_scale (clipped to 1) | moved | graspable | openable | movable | container``.
Padding rows are zero with ``mask`` False; ``goal_node`` is -1 when the goal's target is not in the graph.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from kgm3po.knowledge.graph import SceneGraph
from kgm3po.knowledge.noise import NoiseConfig, perturb
from kgm3po.knowledge.relations import RELATIONS
from kgm3po.tasks.base import AFFORDANCES

CENTRE, EXTENT, ROTATION = slice(0, 3), slice(3, 6), slice(6, 12)
GEOMETRY = slice(CENTRE.start, ROTATION.stop)
"""Centre, extent and rotation columns together."""
EMBEDDING_START = GEOMETRY.stop


def feature_dim(embed_dim: int) -> int:
    return EMBEDDING_START + embed_dim + 3 + len(AFFORDANCES)


def graph_space(n_max: int, embed_dim: int) -> gym.spaces.Dict:
    """The observation space of the ``graph`` entry."""
    return gym.spaces.Dict(
        {
            "nodes": gym.spaces.Box(-np.inf, np.inf, (n_max, feature_dim(embed_dim)), np.float32),
            "mask": gym.spaces.Box(0, 1, (n_max,), np.bool_),
            "edges": gym.spaces.Box(0, 1, (len(RELATIONS), n_max, n_max), np.bool_),
            "goal_node": gym.spaces.Box(-1, n_max - 1, (), np.int64),
        }
    )


class GraphTensors:
    """Writes a ``SceneGraph`` into preallocated arrays (label columns only when labels change)."""

    def __init__(self, n_max: int, embed_dim: int, seen_scale: int) -> None:
        self.n_max, self.embed_dim, self.seen_scale = n_max, embed_dim, seen_scale
        self.nodes = np.zeros((n_max, feature_dim(embed_dim)), np.float32)
        self.mask = np.zeros(n_max, bool)
        self.goal_node = np.array(-1, np.int64)
        self._flags = EMBEDDING_START + embed_dim

    def write_labels(self, graph: SceneGraph) -> None:
        """Embeddings and affordances of every present node; clears absent slots."""
        self.nodes[:] = 0.0
        for i, node in enumerate(graph.nodes):
            self.mask[i] = node is not None
            if node is None:
                continue
            self.nodes[i, EMBEDDING_START : self._flags] = node.embedding
            for k, name in enumerate(AFFORDANCES):
                self.nodes[i, self._flags + 3 + k] = name in node.affordances

    def write_state(self, graph: SceneGraph, noise: NoiseConfig, rng: np.random.Generator) -> None:
        """Boxes (noisy when ``noise`` is not clean) and the per-step flags of the present nodes."""
        slots = graph.present()
        if not slots:
            return
        nodes = [graph.nodes[i] for i in slots]
        n = len(nodes)
        yaw = np.array([node.box.yaw for node in nodes])
        c, s = np.cos(yaw), np.sin(yaw)
        block = np.empty((n, GEOMETRY.stop - GEOMETRY.start))
        block[:, CENTRE] = [node.box.centre for node in nodes]
        block[:, EXTENT] = [node.box.extent for node in nodes]
        if noise.clean:  # the rotation's first two columns, (c, s, 0) and (-s, c, 0), written directly
            r = ROTATION.start
            block[:, r], block[:, r + 1], block[:, r + 2] = c, s, 0.0
            block[:, r + 3], block[:, r + 4], block[:, r + 5] = -s, c, 0.0
        else:
            rot = np.zeros((n, 3, 3))
            rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
            centre, extent, rot = perturb(block[:, CENTRE], block[:, EXTENT], rot, noise, rng)
            block = np.concatenate([centre, extent, rot[:, :, 0], rot[:, :, 1]], axis=1)
        rows = np.array(slots)
        self.nodes[rows, GEOMETRY] = block
        step, scale = graph.step, self.seen_scale
        flags = [(node.visible, min(node.steps_since_seen(step) / scale, 1.0), node.moved) for node in nodes]
        self.nodes[rows, self._flags : self._flags + 3] = flags

    @staticmethod
    def write_states(tensors: list[GraphTensors], graphs: list[SceneGraph]) -> None:
        """``write_state`` of several clean (noise-free) graphs at once: one block over all their present nodes,
        the same values as writing each alone."""
        slots = [g.present() for g in graphs]
        nodes = [g.nodes[i] for g, present in zip(graphs, slots, strict=True) for i in present]
        if not nodes:
            return
        n = len(nodes)
        yaw = np.array([node.box.yaw for node in nodes])
        c, s = np.cos(yaw), np.sin(yaw)
        block = np.empty((n, GEOMETRY.stop - GEOMETRY.start + 3))
        block[:, CENTRE] = [node.box.centre for node in nodes]
        block[:, EXTENT] = [node.box.extent for node in nodes]
        r = ROTATION.start
        block[:, r], block[:, r + 1], block[:, r + 2] = c, s, 0.0
        block[:, r + 3], block[:, r + 4], block[:, r + 5] = -s, c, 0.0
        flags = ROTATION.stop
        clocks = [(g.step, t.seen_scale) for t, g, present in zip(tensors, graphs, slots, strict=True) for _ in present]
        block[:, flags:] = [
            (node.visible, min(node.steps_since_seen(step) / scale, 1.0), node.moved)
            for node, (step, scale) in zip(nodes, clocks, strict=True)
        ]
        at = 0
        for t, present in zip(tensors, slots, strict=True):
            if present:
                rows = np.array(present)
                part = block[at : at + len(present)]
                t.nodes[rows, GEOMETRY] = part[:, GEOMETRY]
                t.nodes[rows, t._flags : t._flags + 3] = part[:, flags:]
                at += len(present)

    def observation(self, graph: SceneGraph) -> dict[str, np.ndarray]:
        return {
            "nodes": self.nodes.copy(),
            "mask": self.mask.copy(),
            "edges": graph.edges.copy(),
            "goal_node": self.goal_node.copy(),
        }
