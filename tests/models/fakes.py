"""Hand-built observation spaces and random batched observations for the models tests."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from kgm3po.knowledge.tensors import graph_space

N_MAX, EMBED, PROPRIO = 16, 384, 22


def make_space(graph: bool, image: int = 64) -> gym.spaces.Dict:
    spaces: dict[str, gym.Space] = {
        "rgb": gym.spaces.Box(0, 255, (3, image, image), np.uint8),
        "proprio": gym.spaces.Box(-np.inf, np.inf, (PROPRIO,), np.float32),
        "goal": gym.spaces.Box(-1.0, 1.0, (EMBED,), np.float32),
        "task_id": gym.spaces.Box(0.0, 1.0, (5,), np.float32),
    }
    if graph:
        spaces["graph"] = graph_space(N_MAX, EMBED)
    return gym.spaces.Dict(spaces)


def random_obs(batch: int, seed: int = 0, graph: bool = True, image: int = 64) -> dict:
    """A batched numpy observation; padding rows and edges touching them hold garbage on purpose."""
    rng = np.random.default_rng(seed)
    obs = {
        "rgb": rng.integers(0, 256, (batch, 3, image, image), dtype=np.uint8),
        "proprio": rng.normal(size=(batch, PROPRIO)).astype(np.float32),
        "goal": rng.normal(size=(batch, EMBED)).astype(np.float32),
        "task_id": np.eye(5, dtype=np.float32)[rng.integers(0, 5, batch)],
    }
    if graph:
        n_valid = rng.integers(3, N_MAX, batch)
        mask = np.zeros((batch, N_MAX), bool)
        for b, n in enumerate(n_valid):
            mask[b, rng.permutation(N_MAX)[:n]] = True
        mask[:, 0] = True  # slot 0 is the end-effector (the tensor contract)
        nodes = rng.normal(size=(batch, N_MAX, 19 + EMBED)).astype(np.float32)
        edges = rng.random((batch, 9, N_MAX, N_MAX)) < 0.3
        goal_node = np.array([rng.choice(np.flatnonzero(m)) for m in mask], np.int64)
        obs["graph"] = {"nodes": nodes, "mask": mask, "edges": edges, "goal_node": goal_node}
    return obs
