"""Observation extensions: later stages add observation entries to the env without the env importing them.

The knowledge stage registers ``kg`` (the online scene graph): ``obs_mode="camera+kg"`` looks it up here.
An extension is built as ``factory(world, settings)`` with a ``World`` — what of the env it may read — and
must provide ``space`` (a Gymnasium space), ``reset(wrist_frame, rng)``, ``step(wrist_frame)`` and
``observation() -> dict``; the env renders the wrist frame once per step with depth and instance
segmentation and shares it with the extension.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from kgm3po.sim.backend import MujocoBackend
from kgm3po.tasks import Task


@dataclass(frozen=True)
class World:
    """What an observation extension sees of its env: the simulation, the task (its objects and goal), and the
    env's observation-noise terms (``observe("depth", array)``)."""

    sim: MujocoBackend
    task: Task
    observe: Callable[[str, np.ndarray], np.ndarray]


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
