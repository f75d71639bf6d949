"""Models stage (architecture §6): image encoder ``f_ψ``, graph encoder ``h_φ``, text projection and the fusion."""

from __future__ import annotations

from kgm3po.models.config import ENCODER_PRESETS, EncoderConfig, encoder_config
from kgm3po.models.fusion import ObservationEncoder, obs_to_torch
from kgm3po.models.graph import GraphEncoder, RelationalLayer
from kgm3po.models.image import ImageEncoder
from kgm3po.models.text import TextProjection

__all__ = [
    "ENCODER_PRESETS",
    "EncoderConfig",
    "GraphEncoder",
    "ImageEncoder",
    "ObservationEncoder",
    "RelationalLayer",
    "TextProjection",
    "encoder_config",
    "obs_to_torch",
]
