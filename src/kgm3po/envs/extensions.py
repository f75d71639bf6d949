"""Observation extensions: later stages add observation entries to the env without the env importing them.

The knowledge stage registers ``kg`` (the online scene graph): ``obs_mode="camera+kg"`` looks it up here.
An extension is built as ``factory(env, settings)`` and must provide ``space`` (a Gymnasium space),
``reset(wrist_frame, rng)``, ``step(wrist_frame)`` and ``observation() -> dict``; the env renders the wrist
frame once per step with depth and instance segmentation and shares it with the extension.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

OBSERVATION_EXTENSIONS: dict[str, Callable[[Any, Any], Any]] = {}


def register_observation_extension(name: str, factory: Callable[[Any, Any], Any]) -> None:
    OBSERVATION_EXTENSIONS[name] = factory


def observation_extension(name: str) -> Callable[[Any, Any], Any]:
    if name not in OBSERVATION_EXTENSIONS:
        raise ValueError(
            f"observation extension {name!r} is not registered (registered: {', '.join(OBSERVATION_EXTENSIONS)}); "
            "import kgm3po to register the built-in ones"
        )
    return OBSERVATION_EXTENSIONS[name]
