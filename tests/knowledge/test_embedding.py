"""Node-label embedders: the MiniLM sentence embedder, and CLIP loading checked on a tiny random model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kgm3po.knowledge import embedding
from kgm3po.knowledge.embedding import ClipEmbedder, Embedder, SentenceEmbedder, make_embedder, register_embedder

LABELS = ["red cube", "red block", "bin", "drawer handle", "table", "robot end-effector"]


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))


def test_sentence_embedder(tmp_path, monkeypatch):
    monkeypatch.setenv("KGM3PO_CACHE", str(tmp_path))
    emb = make_embedder()
    assert isinstance(emb, SentenceEmbedder) and isinstance(emb, Embedder)
    assert emb.dim == 384 and emb.embed_image(np.zeros((8, 8, 3), np.uint8)) is None
    cube = emb.embed_text("red cube")
    assert cube.shape == (384,) and cube.dtype == np.float32
    assert abs(np.linalg.norm(cube) - 1) < 1e-5
    assert emb.embed_text("red cube") is cube
    block, handle = emb.embed_text("red block"), emb.embed_text("drawer handle")
    assert not np.allclose(cube, handle)
    assert _cos(cube, block) > _cos(cube, handle) + 0.2
    with pytest.raises(ValueError):
        cube[0] = 0.0  # cached vectors are read-only


@pytest.fixture(scope="module")
def tiny_clip_dir(tmp_path_factory) -> Path:
    """A randomly initialised CLIP (projection 16, image 32) and a word-level tokenizer, saved like a real one."""
    import torch
    from tokenizers import Tokenizer, models, pre_tokenizers, processors
    from transformers import CLIPConfig, CLIPModel, PreTrainedTokenizerFast

    out = tmp_path_factory.mktemp("tiny_clip")
    specials = ["<pad>", "<unk>", "<bos>", "<eos>"]
    words = sorted({w for label in LABELS for w in label.split()})
    vocab = {w: i for i, w in enumerate(specials + words)}
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    tok.post_processor = processors.TemplateProcessing(
        single="<bos> $A <eos>", special_tokens=[("<bos>", vocab["<bos>"]), ("<eos>", vocab["<eos>"])]
    )
    tokenizer = PreTrainedTokenizerFast(
        tokenizer_object=tok, pad_token="<pad>", unk_token="<unk>", bos_token="<bos>", eos_token="<eos>"
    )
    text = dict(
        vocab_size=32,
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=1,
        num_attention_heads=2,
        max_position_embeddings=16,
        pad_token_id=vocab["<pad>"],
        bos_token_id=vocab["<bos>"],
        eos_token_id=vocab["<eos>"],
    )
    vision = dict(
        hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2, image_size=32, patch_size=8
    )
    assert len(vocab) <= text["vocab_size"]
    torch.manual_seed(0)
    CLIPModel(CLIPConfig(text_config=text, vision_config=vision, projection_dim=16)).save_pretrained(out)
    tokenizer.save_pretrained(out)
    return out


@pytest.fixture(scope="module")
def tiny_clip(tiny_clip_dir) -> ClipEmbedder:
    return ClipEmbedder(tiny_clip_dir)


def test_clip_text(tiny_clip):
    assert isinstance(tiny_clip, Embedder) and tiny_clip.dim == 16
    vecs = [tiny_clip.embed_text(label) for label in LABELS]
    for v in vecs:
        assert v.shape == (16,) and v.dtype == np.float32
        assert abs(np.linalg.norm(v) - 1) < 1e-5
    assert tiny_clip.embed_text("red cube") is vecs[0]  # cache hit
    tiny_clip._cache.clear()
    assert np.allclose(tiny_clip.embed_text("red cube"), vecs[0], atol=1e-6)  # deterministic recompute
    assert not np.allclose(vecs[0], vecs[3])


def test_clip_image(tiny_clip):
    crop = np.random.default_rng(0).integers(0, 256, size=(20, 30, 3), dtype=np.uint8)
    v = tiny_clip.embed_image(crop)
    assert v.shape == (16,) and v.dtype == np.float32
    assert abs(np.linalg.norm(v) - 1) < 1e-5
    assert np.allclose(tiny_clip.embed_image(crop), v, atol=1e-6)
    assert not np.allclose(tiny_clip.embed_image(255 - crop), v)
    assert tiny_clip.embed_image(np.zeros((300, 7, 3), np.uint8)).shape == (16,)  # extreme aspect ratio
    with pytest.raises(ValueError, match="H, W, 3"):
        tiny_clip.embed_image(np.zeros((20, 30), np.uint8))


def test_make_embedder_clip(tiny_clip_dir):
    emb = make_embedder("clip", path=str(tiny_clip_dir))
    assert isinstance(emb, ClipEmbedder) and emb.dim == 16
    with pytest.raises(ValueError, match="path="):
        make_embedder("clip")


def test_clip_bad_paths(tmp_path):
    with pytest.raises(ValueError, match="save_pretrained") as err:
        ClipEmbedder(tmp_path / "missing")
    assert str(tmp_path / "missing") in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ValueError, match="save_pretrained"):
        ClipEmbedder(tmp_path)  # a directory without config.json
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "bert"}))
    with pytest.raises(ValueError, match="'bert'"):
        ClipEmbedder(tmp_path)


def test_clip_missing_tokenizer(tiny_clip_dir, tmp_path):
    for name in ("config.json", "model.safetensors"):
        (tmp_path / name).write_bytes((tiny_clip_dir / name).read_bytes())
    with pytest.raises(ValueError, match="no tokenizer files"):
        ClipEmbedder(tmp_path)
    (tmp_path / "tokenizer.json").write_text("{not json")
    with pytest.raises(ValueError, match="cannot load"):
        ClipEmbedder(tmp_path)


def test_registry(monkeypatch):
    monkeypatch.setattr(embedding, "EMBEDDERS", dict(embedding.EMBEDDERS))
    with pytest.raises(ValueError, match="clip, sentence"):
        make_embedder("nope")

    class Constant:
        name, dim = "constant", 2

        def __init__(self, scale: float = 1.0) -> None:
            self.scale = scale

        def embed_text(self, label: str) -> np.ndarray:
            return np.array([1.0, 0.0], np.float32)

        def embed_image(self, rgb: np.ndarray) -> np.ndarray | None:
            return None

    register_embedder("constant", Constant)
    emb = make_embedder("constant", scale=2.0)
    assert isinstance(emb, Constant) and emb.scale == 2.0 and isinstance(emb, Embedder)
    with pytest.raises(ValueError, match="already registered"):
        register_embedder("constant", Constant)
    register_embedder("constant", SentenceEmbedder, replace=True)
    assert isinstance(make_embedder("constant"), SentenceEmbedder)
