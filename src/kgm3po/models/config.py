"""Sizes of the observation encoder (architecture §6) and the named presets ``small`` / ``default`` / ``large``."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from kgm3po.settings import unknown


@dataclass(frozen=True)
class EncoderConfig:
    """Widths of ``f_ψ`` (image), ``h_φ`` (graph), the fusion projections and the graph switch."""

    image_channels: int = 32
    """Channels of each of the four 3×3 conv layers of ``f_ψ``."""
    image_dim: int = 128
    """Output width of ``f_ψ`` (``z``)."""
    image_proj: int = 64
    """Output width of ``W_I`` in the fused state."""
    graph_hidden: int = 64
    """Node-state width of ``h_φ``."""
    graph_layers: int = 2
    """Relation-typed message-passing layers of ``h_φ`` (0 = input projection and readout only)."""
    knowledge_dim: int = 32
    """Width of the graph readout ``q_t`` and of ``W_K q_t`` in the fused state."""
    text_dim: int = 32
    """Output width of ``W_T`` (projection of the frozen goal embedding)."""
    relations: int = 9
    """Relation types ``R`` (first axis of ``edges``); must match the observation space."""
    readout_heads: int = 4
    """Heads of the goal-conditioned attention readout; must divide ``graph_hidden``."""
    use_graph: bool = True
    """Encode the ``graph`` observation (KG-M3PO); False gives the camera-only encoder."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "int" and value < (0 if f.name == "graph_layers" else 1):
                raise ValueError(f"EncoderConfig.{f.name} must be positive, got {value}")
        if self.graph_hidden % self.readout_heads:
            raise ValueError(f"readout_heads {self.readout_heads} must divide graph_hidden {self.graph_hidden}")


ENCODER_PRESETS: dict[str, EncoderConfig] = {
    "small": EncoderConfig(
        image_channels=16, image_dim=64, image_proj=32, graph_hidden=32, knowledge_dim=16, text_dim=16
    ),
    "default": EncoderConfig(),
    "large": EncoderConfig(
        image_channels=64,
        image_dim=256,
        image_proj=128,
        graph_hidden=128,
        graph_layers=3,
        knowledge_dim=64,
        text_dim=64,
    ),
}


def encoder_config(name_or_cfg: str | EncoderConfig | dict[str, Any] | None = None) -> EncoderConfig:
    """An ``EncoderConfig`` from a preset name, a config, a dict of field overrides of ``default``, or None."""
    if name_or_cfg is None:
        return ENCODER_PRESETS["default"]
    if isinstance(name_or_cfg, EncoderConfig):
        return name_or_cfg
    if isinstance(name_or_cfg, str):
        if name_or_cfg not in ENCODER_PRESETS:
            raise unknown("encoder preset", name_or_cfg, ENCODER_PRESETS, "")
        return ENCODER_PRESETS[name_or_cfg]
    if isinstance(name_or_cfg, dict):
        names = {f.name for f in fields(EncoderConfig)}
        extra = sorted(set(name_or_cfg) - names)
        if extra:
            raise ValueError(f"unknown encoder setting(s) {', '.join(extra)}; valid: {', '.join(sorted(names))}")
        return replace(ENCODER_PRESETS["default"], **name_or_cfg)
    raise ValueError(f"encoder config must be a preset name, EncoderConfig or dict, got {type(name_or_cfg).__name__}")
