"""``obs_to_torch``: nested dicts, dtypes, zero-copy, batch dim."""

from __future__ import annotations

import warnings

import numpy as np
import torch

from kgm3po.models import obs_to_torch
from tests.models.fakes import random_obs


def test_nested_dtypes_and_zero_copy() -> None:
    obs = random_obs(2)
    t = obs_to_torch(obs, "cpu")
    assert t["rgb"].dtype == torch.uint8 and t["proprio"].dtype == torch.float32
    g = t["graph"]
    assert g["mask"].dtype == torch.bool and g["edges"].dtype == torch.bool
    assert g["nodes"].dtype == torch.float32 and g["goal_node"].dtype == torch.int64
    assert g["edges"].shape == (2, 9, 16, 16) and g["goal_node"].shape == (2,)
    obs["graph"]["nodes"][0, 0, 0] = 123.0  # shares memory with the array
    assert g["nodes"][0, 0, 0].item() == 123.0
    for key, value in obs.items():
        if key != "graph":
            np.testing.assert_array_equal(t[key].numpy(), value)


def test_batch_dim_scalar_and_readonly() -> None:
    nodes = np.zeros((16, 403), np.float32)
    nodes.flags.writeable = False
    single = {"goal": np.ones(384, np.float32), "graph": {"nodes": nodes, "goal_node": np.array(3, np.int64)}}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t = obs_to_torch(single, add_batch_dim=True)
    assert t["goal"].shape == (1, 384)
    assert t["graph"]["nodes"].shape == (1, 16, 403)
    assert t["graph"]["goal_node"].shape == (1,) and t["graph"]["goal_node"].dtype == torch.int64
    flipped = obs_to_torch({"x": np.arange(4)[::-1]})["x"]
    assert flipped.tolist() == [3, 2, 1, 0]
