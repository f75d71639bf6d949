"""Semantic embeddings of scene-graph node labels (and, for CLIP, of image crops).

Two embedders ship:

* ``SentenceEmbedder`` (default, 384-d): the table-backed all-MiniLM-L6-v2 embedder of
  :mod:`kgm3po.envs.language`, with an in-memory per-label cache on top. Text only.
* ``ClipEmbedder``: CLIP text and image towers, loaded from a local directory only.

The issue asked for ``open_clip``, but ``open_clip_torch`` needs ``torchvision``, whose binary does not load
against the pinned ``torch 2.13.0+cpu`` build. The CLIP embedder therefore reads the Hugging Face
``transformers`` ``CLIPModel`` format: a directory written by ``save_pretrained`` (model + tokenizer), e.g.
``openai/clip-vit-base-patch32`` downloaded by the user beforehand (512-d). Nothing is fetched at run time.
Image crops are resized and normalised with plain torch, so no image-processor backend is needed.

Use :func:`make_embedder` to build one by name; :func:`register_embedder` plugs in others.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from kgm3po.envs import language
from kgm3po.settings import unknown

if TYPE_CHECKING:
    import torch

# OpenAI CLIP pixel statistics, used when the directory has no preprocessor_config.json.
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)


@runtime_checkable
class Embedder(Protocol):
    """Maps a node label (and optionally an RGB crop) to a unit-norm float32 vector of length ``dim``."""

    name: str
    dim: int

    def embed_text(self, label: str) -> np.ndarray: ...

    def embed_image(self, rgb: np.ndarray) -> np.ndarray | None: ...


def _unit(vec: np.ndarray) -> np.ndarray:
    """L2-normalised float32 copy, marked read-only so cached vectors cannot be changed by callers."""
    out = np.array(vec, dtype=np.float32).reshape(-1)
    out /= max(float(np.linalg.norm(out)), 1e-12)
    out.flags.writeable = False
    return out


class SentenceEmbedder:
    """all-MiniLM-L6-v2 label embeddings (384-d) via :func:`kgm3po.envs.language.embed`; no image tower."""

    name = f"sentence/{language.MODEL_NAME}"
    dim = language.EMBED_DIM

    def __init__(self) -> None:
        self._cache: dict[str, np.ndarray] = {}

    def embed_text(self, label: str) -> np.ndarray:
        vec = self._cache.get(label)
        if vec is None:
            vec = self._cache[label] = _unit(language.embed(label))
        return vec

    def embed_image(self, rgb: np.ndarray) -> np.ndarray | None:
        return None


class ClipEmbedder:
    """CLIP text + image embeddings from a local ``CLIPModel.save_pretrained`` directory."""

    def __init__(self, path: str | Path, device: str = "cpu") -> None:
        path = Path(path).expanduser()
        expected = "expected a local directory saved with transformers CLIPModel/tokenizer .save_pretrained()"
        config_file = path / "config.json"
        if not config_file.is_file():
            raise ValueError(f"no CLIP model at {path}: {expected}")
        try:
            config = json.loads(config_file.read_text())
            model_type = config.get("model_type") if isinstance(config, dict) else None
        except (OSError, ValueError) as e:
            raise ValueError(f"unreadable config.json in {path}: {expected}") from e
        if model_type != "clip":
            raise ValueError(f"{path} holds a {model_type!r} model, not 'clip': {expected}")

        if not (path / "tokenizer.json").is_file() and not (path / "vocab.json").is_file():
            # transformers 5 would silently build an empty tokenizer here
            raise ValueError(f"no tokenizer files (tokenizer.json or vocab.json + merges.txt) in {path}: {expected}")

        import torch
        from transformers import AutoTokenizer, CLIPModel

        try:
            model = CLIPModel.from_pretrained(path, local_files_only=True)
            self._tokenizer = AutoTokenizer.from_pretrained(path, local_files_only=True)
        except Exception as e:  # corrupt weights/tokenizer surface as many exception types
            raise ValueError(f"cannot load CLIP model/tokenizer from {path} ({type(e).__name__}): {expected}") from e

        self._torch = torch
        self._device = torch.device(device)
        self._model = model.float().eval().to(self._device)
        self.name = f"clip/{path.name}"
        self.dim = int(model.config.projection_dim)
        self.image_size = int(model.config.vision_config.image_size)
        self._max_tokens = int(model.config.text_config.max_position_embeddings)
        mean, std = _pixel_stats(path)
        self._mean = torch.tensor(mean, dtype=torch.float32, device=self._device).view(1, 3, 1, 1)
        self._std = torch.tensor(std, dtype=torch.float32, device=self._device).view(1, 3, 1, 1)
        self._cache: dict[str, np.ndarray] = {}

    def embed_text(self, label: str) -> np.ndarray:
        vec = self._cache.get(label)
        if vec is None:
            tokens = self._tokenizer(label, truncation=True, max_length=self._max_tokens, return_tensors="pt")
            with self._torch.inference_mode():
                out = self._model.text_model(
                    input_ids=tokens["input_ids"].to(self._device),
                    attention_mask=tokens["attention_mask"].to(self._device),
                )
                feats = self._model.text_projection(out.pooler_output)
            vec = self._cache[label] = _unit(feats[0].cpu().numpy())
        return vec

    def embed_image(self, rgb: np.ndarray) -> np.ndarray:
        pixels = self._preprocess(rgb)
        with self._torch.inference_mode():
            out = self._model.vision_model(pixel_values=pixels)
            feats = self._model.visual_projection(out.pooler_output)
        return _unit(feats[0].cpu().numpy())

    def _preprocess(self, rgb: np.ndarray) -> torch.Tensor:
        """(H, W, 3) uint8 → (1, 3, S, S): shortest side resized to S (bicubic), centre crop, CLIP normalisation."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] == 0 or rgb.shape[1] == 0:
            raise ValueError(f"expected an (H, W, 3) RGB crop, got shape {rgb.shape}")
        torch = self._torch
        x = torch.from_numpy(np.ascontiguousarray(rgb, dtype=np.float32) / 255.0).to(self._device)
        x = x.permute(2, 0, 1).unsqueeze(0)
        h, w = rgb.shape[:2]
        s = self.image_size
        scale = s / min(h, w)
        size = (max(s, round(h * scale)), max(s, round(w * scale)))
        x = torch.nn.functional.interpolate(x, size=size, mode="bicubic", align_corners=False, antialias=True)
        top, left = (size[0] - s) // 2, (size[1] - s) // 2
        x = x[:, :, top : top + s, left : left + s].clamp(0.0, 1.0)
        return (x - self._mean) / self._std


def _pixel_stats(path: Path) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Image mean/std from the directory's preprocessor_config.json, else the OpenAI CLIP values."""
    cfg_file = path / "preprocessor_config.json"
    if cfg_file.is_file():
        try:
            cfg = json.loads(cfg_file.read_text())
            mean, std = tuple(map(float, cfg["image_mean"])), tuple(map(float, cfg["image_std"]))
            if len(mean) == 3 and len(std) == 3:
                return mean, std
        except (OSError, ValueError, KeyError, TypeError):
            pass
    return CLIP_MEAN, CLIP_STD


def _make_clip(path: str | Path | None = None, device: str = "cpu") -> ClipEmbedder:
    if path is None:
        raise ValueError("the 'clip' embedder needs path= (a local CLIPModel.save_pretrained directory)")
    return ClipEmbedder(path, device=device)


EMBEDDERS: dict[str, Callable[..., Embedder]] = {"sentence": SentenceEmbedder, "clip": _make_clip}


def register_embedder(name: str, factory: Callable[..., Embedder], *, replace: bool = False) -> None:
    """Make ``make_embedder(name, **kwargs)`` call ``factory(**kwargs)``; ``replace=True`` overrides a name."""
    if name in EMBEDDERS and not replace:
        raise ValueError(f"embedder {name!r} is already registered (pass replace=True to override)")
    EMBEDDERS[name] = factory


def make_embedder(name: str = "sentence", **kwargs: Any) -> Embedder:
    """Build a registered embedder by name, e.g. ``make_embedder("clip", path="~/models/clip-vit-b32")``."""
    factory = EMBEDDERS.get(name)
    if factory is None:
        raise unknown("embedder", name, sorted(EMBEDDERS), "names")
    return factory(**kwargs)
