"""Graph quality against a reference graph (ground truth): centre error, box IoU, relation precision/recall.

Nodes are matched by key (instance identity). Centre error and IoU are taken over the nodes that are
visible now in the graph under test and present in the reference; the table is reported on its own (its
extent is never fully observed, so its box centre says little about perception quality). Relations are
compared over pairs of nodes present in both graphs (node recall is reported separately), twice: at the
refresh steps, where the graph has just recomputed the relations of every flagged node (``relations``), and
over every step (``relations_all_steps``), which also counts the up-to ``refresh_every - 1`` steps of
staleness the design accepts between refreshes.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from kgm3po.knowledge.boxes import box_iou
from kgm3po.knowledge.graph import EE_KEY, SceneGraph
from kgm3po.knowledge.relations import RELATIONS

EXCLUDED = ("table", EE_KEY)


@dataclass
class QualityTally:
    """Running sums over many graph comparisons."""

    centre_err: list[float] = field(default_factory=list)
    iou: list[float] = field(default_factory=list)
    table_centre_err: list[float] = field(default_factory=list)
    counts: dict[tuple[bool, str, str], int] = field(default_factory=lambda: defaultdict(int))
    """(at a refresh step, relation, tp / fp / fn) -> count."""
    by_key: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    """Centre errors per node key (visible steps), e.g. to see that a closed drawer's hidden body dominates."""
    nodes_ref: int = 0
    nodes_found: int = 0

    def add(self, test: SceneGraph, ref: SceneGraph, fresh: bool = True) -> None:
        """Compare one graph with its reference at the same step (``fresh``: a refresh step of ``test``)."""
        ref_slots = {n.key: i for i, n in enumerate(ref.nodes) if n is not None}
        test_slots = {n.key: i for i, n in enumerate(test.nodes) if n is not None}
        common = [k for k in test_slots if k in ref_slots]
        self.nodes_ref += sum(k != EE_KEY for k in ref_slots)
        self.nodes_found += sum(k != EE_KEY for k in common)
        for k in common:
            a, b = test.nodes[test_slots[k]], ref.nodes[ref_slots[k]]
            err = float(np.linalg.norm(a.box.centre - b.box.centre))  # type: ignore[union-attr]
            if k == "table":
                self.table_centre_err.append(err)
            elif k not in EXCLUDED and a.visible:  # type: ignore[union-attr]
                self.centre_err.append(err)
                self.by_key[k].append(err)
                self.iou.append(box_iou(a.box, b.box))  # type: ignore[union-attr]
        ti = np.array([test_slots[k] for k in common])
        ri = np.array([ref_slots[k] for k in common])
        if not len(common):
            return
        off_diag = ~np.eye(len(common), dtype=bool)
        for r, name in enumerate(RELATIONS):
            t = test.edges[r][np.ix_(ti, ti)] & off_diag
            g = ref.edges[r][np.ix_(ri, ri)] & off_diag
            for at in {fresh, False}:
                self.counts[at, name, "tp"] += int((t & g).sum())
                self.counts[at, name, "fp"] += int((t & ~g).sum())
                self.counts[at, name, "fn"] += int((~t & g).sum())

    def summary(self) -> dict[str, object]:
        def ratio(a: int, b: int) -> float | None:
            return round(a / b, 4) if b else None

        def rel(at: bool) -> dict[str, dict[str, float | int | None]]:
            c = self.counts
            out = {}
            for name in RELATIONS:
                tp, fp, fn = c[at, name, "tp"], c[at, name, "fp"], c[at, name, "fn"]
                out[name] = {"precision": ratio(tp, tp + fp), "recall": ratio(tp, tp + fn), "support": tp + fn}
            return out

        return {
            "centre_err_m": round(float(np.mean(self.centre_err)), 5) if self.centre_err else None,
            "centre_err_p90_m": round(float(np.percentile(self.centre_err, 90)), 5) if self.centre_err else None,
            "box_iou": round(float(np.mean(self.iou)), 4) if self.iou else None,
            "table_centre_err_m": round(float(np.mean(self.table_centre_err)), 4) if self.table_centre_err else None,
            "node_recall": ratio(self.nodes_found, self.nodes_ref),
            "centre_err_by_node_m": {k: round(float(np.mean(v)), 4) for k, v in sorted(self.by_key.items())},
            "relations": rel(True),
            "relations_all_steps": rel(False),
        }
