"""Knowledge stage: perception from RGB-D -> online 3-D scene graph -> relations -> tensors (architecture §5)."""

from __future__ import annotations

from kgm3po.envs.extensions import register_observation_extension
from kgm3po.knowledge.config import KGConfig
from kgm3po.knowledge.graph import Node, SceneGraph
from kgm3po.knowledge.noise import NOISE_PRESETS
from kgm3po.knowledge.online import OnlineGraph
from kgm3po.knowledge.relations import RELATIONS, RelationConfig
from kgm3po.knowledge.sources import GRAPH_SOURCES, GraphSource, register_source

register_observation_extension("kg", OnlineGraph)

__all__ = [
    "GRAPH_SOURCES",
    "NOISE_PRESETS",
    "RELATIONS",
    "GraphSource",
    "KGConfig",
    "Node",
    "OnlineGraph",
    "RelationConfig",
    "SceneGraph",
    "register_source",
]
