"""The scene graph: nodes (an object's belief: box, label, embedding, flags) and typed directed edges.

Node order is the slot order of the tensors: the end-effector first, then the scene instances in scene
order (table, then the task's objects). It never depends on which object is the goal's target, so the
order leaks nothing; ``goal_node`` comes from a label query.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kgm3po.knowledge.boxes import Box
from kgm3po.knowledge.relations import RELATIONS, relation_index

EE_KEY = "ee"
EE_LABEL = "robot gripper"


@dataclass
class Node:
    """What the graph believes about one object."""

    key: str
    """Stable identity: the scene instance name (``cube_1``, ``drawer``) or ``ee``."""
    label: str
    """Semantic label, e.g. ``red cube``."""
    box: Box
    """Gravity-aligned box in the robot base frame."""
    affordances: frozenset[str] = frozenset()
    embedding: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    visible: bool = False
    """Seen by the wrist camera in the latest step."""
    last_seen: int = -1
    """Step at which the wrist (or, at reset, a scan) camera last saw it; -1: never."""
    moved: bool = False
    """Flagged by the moved-object detector since the last refresh."""

    def steps_since_seen(self, step: int) -> int:
        return step - self.last_seen if self.last_seen >= 0 else step + 1

    def to_json(self, step: int) -> dict[str, Any]:
        return {
            "key": self.key,
            "label": self.label,
            "centre": np.round(self.box.centre, 5).tolist(),
            "extent": np.round(self.box.extent, 5).tolist(),
            "yaw": round(float(self.box.yaw), 5),
            "affordances": sorted(self.affordances),
            "visible": self.visible,
            "steps_since_seen": self.steps_since_seen(step),
            "moved": self.moved,
        }


class SceneGraph:
    """Nodes in slot order plus ``edges[R, n_max, n_max]`` (``edges[r, i, j]``: node i <relation r> node j)."""

    def __init__(self, n_max: int) -> None:
        self.n_max = n_max
        self.nodes: list[Node | None] = [None] * n_max
        self.edges = np.zeros((len(RELATIONS), n_max, n_max), bool)
        self.step = 0

    # ---------------------------------------------------------------- access
    def present(self) -> list[int]:
        return [i for i, n in enumerate(self.nodes) if n is not None]

    def __iter__(self):
        return (n for n in self.nodes if n is not None)

    def __len__(self) -> int:
        return len(self.present())

    def index(self, key: str) -> int:
        """Slot of the node with this key; ``KeyError`` if absent."""
        for i, n in enumerate(self.nodes):
            if n is not None and n.key == key:
                return i
        raise KeyError(f"no node {key!r}; nodes: {', '.join(n.key for n in self)}")

    def node(self, key: str) -> Node:
        return self.nodes[self.index(key)]  # type: ignore[return-value]

    # ---------------------------------------------------------------- queries
    def find(self, label: str) -> list[int]:
        """Slots whose label equals ``label`` (case-insensitive), or, failing that, contains it as words."""
        want = label.strip().lower()
        exact = [i for i, n in enumerate(self.nodes) if n is not None and n.label.lower() == want]
        if exact:
            return exact
        return [i for i, n in enumerate(self.nodes) if n is not None and f" {want} " in f" {n.label.lower()} "]

    def related(self, relation: str, subject: str | None = None, obj: str | None = None) -> list[tuple[str, str]]:
        """(subject label, object label) pairs with ``subject <relation> object``; ``subject`` / ``obj``
        filter by label (``find`` semantics)."""
        r = relation_index(relation)
        rows = self.find(subject) if subject is not None else self.present()
        cols = set(self.find(obj)) if obj is not None else set(self.present())
        return [
            (self.nodes[i].label, self.nodes[j].label)  # type: ignore[union-attr]
            for i in rows
            for j in np.flatnonzero(self.edges[r, i])
            if j in cols
        ]

    def triples(self) -> list[tuple[str, str, str]]:
        """Every edge as (subject key, relation, object key)."""
        out = []
        for r, i, j in zip(*np.nonzero(self.edges), strict=True):
            a, b = self.nodes[i], self.nodes[j]
            if a is not None and b is not None:
                out.append((a.key, RELATIONS[r], b.key))
        return out

    # ---------------------------------------------------------------- export
    def to_json(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "nodes": [dict(slot=i, **self.nodes[i].to_json(self.step)) for i in self.present()],  # type: ignore[union-attr]
            "edges": [{"subject": a, "relation": r, "object": b} for a, r, b in self.triples()],
        }

    def to_networkx(self):
        """A ``networkx.MultiDiGraph``: node attributes from ``to_json``, one edge per relation (key = name)."""
        import networkx as nx

        g = nx.MultiDiGraph(step=self.step)
        for i in self.present():
            n = self.nodes[i]
            g.add_node(n.key, slot=i, **{k: v for k, v in n.to_json(self.step).items() if k != "key"})  # type: ignore[union-attr]
        for a, r, b in self.triples():
            g.add_edge(a, b, key=r, relation=r)
        return g
