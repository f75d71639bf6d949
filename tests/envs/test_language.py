"""Goal embeddings come from the shipped table; the table matches the packaged model."""

from __future__ import annotations

import numpy as np

from kgm3po.envs import language
from kgm3po.tasks import TASKS


def test_every_goal_string_is_in_the_shipped_table():
    table = language.TextEmbedder().table
    for task in TASKS.values():
        missing = [s for s in task.goal_strings() if s not in table]
        assert not missing, f"{task.task_id}: rebuild with `kgm3po embed-goals`: {missing[:3]}"


def test_shipped_table_matches_the_model():
    table = language.TextEmbedder().table
    texts = ["pick up the red cube", "lift the cyan cube"]
    fresh = language.encode_with_model(texts)
    for t, v in zip(texts, fresh, strict=True):
        assert np.allclose(table[t], v, atol=1e-4)
    # different colours give different goals
    assert np.dot(table["pick up the red cube"], table["pick up the blue cube"]) < 0.999


def test_unknown_strings_are_embedded_and_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("KGM3PO_CACHE", str(tmp_path))
    emb = language.TextEmbedder()
    v = emb.embed("put the teapot on the shelf")
    assert v.shape == (384,) and abs(np.linalg.norm(v) - 1) < 1e-4
    assert language.user_cache_path().is_file()
    again = language.TextEmbedder()
    assert np.array_equal(again._user["put the teapot on the shelf"], v)
