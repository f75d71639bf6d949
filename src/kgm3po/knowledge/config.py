"""Every setting of the knowledge stage in one typed config (thresholds of each part nest inside)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from kgm3po.knowledge.amodal import AmodalConfig
from kgm3po.knowledge.noise import noise_preset
from kgm3po.knowledge.perception import PerceptionConfig
from kgm3po.knowledge.relations import RelationConfig
from kgm3po.settings import Bounds, override, unknown, validate

UPDATES = ("live", "static")
"""How the graph changes after its reset build (``KGConfig.updates``)."""


@dataclass(frozen=True)
class KGConfig:
    """The online scene graph of ``obs_mode="camera+kg"``."""

    source: str = "perception"
    """Graph source: ``perception`` (RGB-D + masks) or ``ground_truth`` (simulator geometry), or a registered one."""
    noise: str = "clean"
    """Node-box noise preset for the ablation: ``clean``, ``low``, ``high``."""
    embedder: str = "sentence"
    """Label embedder: ``sentence`` (384-d MiniLM, shipped) or ``clip`` (needs ``embedder_path``)."""
    embedder_path: str | None = None
    """Directory of a CLIP model saved with ``save_pretrained`` (only for ``embedder="clip"``)."""
    n_max: int = 16
    """Node slots of the padded tensors."""
    refresh_every: int = 10
    """Every this many steps the flagged subgraph is refreshed (boxes refit, embeddings, relations)."""
    seen_scale: int = 50
    """``steps since seen`` is divided by this and clipped to 1 in the node features."""
    updates: str = "live"
    """``live``: the sources update the graph every step; ``static`` (an ablation): the graph is built from
    the reset's scans and never updated after, except the end-effector node, which follows the kinematics."""
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    relations: RelationConfig = field(default_factory=RelationConfig)
    amodal: AmodalConfig = field(default_factory=AmodalConfig)

    bounds: ClassVar[Bounds] = {"n_max": (2, None), "refresh_every": (1, None), "seen_scale": (1, None)}
    choices: ClassVar[dict[str, tuple[Any, ...]]] = {"updates": UPDATES}

    def __post_init__(self) -> None:
        validate(self)  # n_max >= 2: the end-effector and one object
        noise_preset(self.noise)  # an unknown preset or source fails where the config is made, not in a worker
        from kgm3po.knowledge.sources import GRAPH_SOURCES  # the registry (sources may be added at run time)

        if self.source not in GRAPH_SOURCES:
            raise unknown("graph source", self.source, GRAPH_SOURCES, "sources")


def kg_config(value: KGConfig | dict[str, Any] | None) -> KGConfig:
    """A ``KGConfig`` from None (defaults), a config, or a dict of overrides (dotted keys reach the nested
    perception / relation / amodal settings, e.g. ``relations.near_max_distance``; ``relations=none`` is the
    no-edges ablation, ``relations.enabled=false``)."""
    if value is None:
        return KGConfig()
    if isinstance(value, KGConfig):
        return value
    if isinstance(value, dict):
        if "relations" in value and str(value["relations"]).strip().lower() in ("none", "null"):
            value = {k: v for k, v in value.items() if k != "relations"} | {"relations.enabled": False}
        return override(KGConfig(), value, what="graph")
    raise ValueError(f"graph settings must be a KGConfig or a dict, got {type(value).__name__}")
