"""Crash-safe training checkpoints: atomic writes, corruption detection, rotation and RNG capture.

File format (little-endian)::

    MAGIC (12 bytes) | format version (uint32) | payload length (uint64) | SHA-256 of payload (32 bytes) | payload

where the payload is ``torch.save(state)``. Loading checks every field before unpickling, and unpickles
with ``weights_only=True`` plus numpy arrays/scalars: a state may hold tensors, numpy arrays and scalars,
dicts (incl. OrderedDict), lists, tuples, sets, str, bytes, numbers, None, ``torch.dtype``/``torch.device``.
That covers ``nn.Module``/optimizer ``state_dict()``, numpy ``bit_generator.state`` dicts and
``random.getstate()``. Arbitrary objects are refused at save time, so every saved file can be resumed.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import pickle
import random
import re
import struct
from collections.abc import Iterable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.dtypes
import torch

from kgm3po.train.run_dir import TMP_SUFFIX, atomic_write_bytes

logger = logging.getLogger(__name__)

MAGIC = b"KGM3PO-CKPT\n"
FORMAT_VERSION = 1
_HEADER = struct.Struct("<IQ32s")
HEADER_SIZE = len(MAGIC) + _HEADER.size

_CKPT_RE = re.compile(r"ckpt_(\d{10,})\.pt")


def _numpy_safe_globals() -> list[Any]:
    """The numpy callables/classes a pickled ndarray or numpy scalar refers to."""
    dtype_classes = [v for v in vars(numpy.dtypes).values() if isinstance(v, type) and issubclass(v, np.dtype)]
    reconstruct = np.zeros(1).__reduce__()[0]
    scalar = np.float64(0).__reduce__()[0]
    return [np.ndarray, np.dtype, reconstruct, scalar, *dtype_classes]


_SAFE_GLOBALS = _numpy_safe_globals()
_SAFE_GLOBAL_NAMES = {f"{g.__module__}.{g.__qualname__}" for g in _SAFE_GLOBALS}


class CheckpointError(ValueError):
    """A checkpoint file is missing, truncated, corrupted, of another format version or lacks keys."""

    def __init__(self, path: Path, problem: str, hint: str = "delete it to resume from the previous checkpoint"):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"checkpoint {self.path}: {problem}; {hint}" if hint else f"checkpoint {self.path}: {problem}")


class Checkpoint(NamedTuple):
    """The checkpoint :meth:`CheckpointManager.load_latest` last loaded."""

    step: int
    path: Path
    state: dict


def _serialise(state: dict) -> bytes:
    buf = io.BytesIO()
    try:
        torch.save(state, buf)
    except (pickle.PicklingError, AttributeError, TypeError) as e:
        raise TypeError(f"checkpoint state cannot be serialised ({e})") from e
    payload = buf.getvalue()
    unsafe = sorted(set(torch.serialization.get_unsafe_globals_in_checkpoint(io.BytesIO(payload))) - _SAFE_GLOBAL_NAMES)
    if unsafe:
        raise TypeError(
            f"checkpoint state holds objects that cannot be reloaded safely ({', '.join(unsafe)}); "
            "store state_dict()s, tensors, numpy arrays and plain containers instead"
        )
    return payload


def encode_checkpoint(state: dict) -> bytes:
    """Serialise ``state`` into the checkpoint file format (header + ``torch.save`` payload)."""
    if not isinstance(state, dict):
        raise TypeError(f"checkpoint state must be a dict, got {type(state).__name__}")
    payload = _serialise(state)
    return MAGIC + _HEADER.pack(FORMAT_VERSION, len(payload), hashlib.sha256(payload).digest()) + payload


def save_checkpoint(path: Path, state: dict) -> Path:
    """Atomically write ``state`` to ``path`` (temp file, fsync, ``os.replace``, fsync of the directory)."""
    return atomic_write_bytes(Path(path), encode_checkpoint(state))


def decode_checkpoint(path: Path, data: bytes, required_keys: Iterable[str] = ()) -> dict:
    """Verify and deserialise checkpoint bytes read from ``path`` (used in error messages)."""
    if len(data) < HEADER_SIZE:
        if MAGIC.startswith(data[: len(MAGIC)]):
            raise CheckpointError(path, f"truncated ({len(data)} bytes, shorter than the {HEADER_SIZE}-byte header)")
        raise CheckpointError(path, "not a kgm3po checkpoint (bad magic bytes)")
    if data[: len(MAGIC)] != MAGIC:
        raise CheckpointError(path, "not a kgm3po checkpoint (bad magic bytes), or its header is corrupted")
    version, length, digest = _HEADER.unpack_from(data, len(MAGIC))
    if version != FORMAT_VERSION:
        raise CheckpointError(
            path,
            f"format version {version}, but this code reads version {FORMAT_VERSION}",
            "resume it with the kgm3po version that wrote it, or delete it",
        )
    payload = memoryview(data)[HEADER_SIZE:]
    if len(payload) < length:
        raise CheckpointError(path, f"truncated ({len(payload)} of {length} payload bytes present)")
    if len(payload) > length:
        raise CheckpointError(path, f"corrupted ({len(payload) - length} unexpected trailing bytes)")
    if hashlib.sha256(payload).digest() != digest:
        raise CheckpointError(path, "corrupted (SHA-256 checksum mismatch)")
    try:
        with torch.serialization.safe_globals(_SAFE_GLOBALS):
            state = torch.load(io.BytesIO(payload), map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, TypeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(path, f"cannot be deserialised ({first})") from e
    if not isinstance(state, dict):
        raise CheckpointError(path, f"holds a {type(state).__name__}, expected a dict")
    missing = [k for k in required_keys if k not in state]
    if missing:
        raise CheckpointError(
            path,
            f"missing keys {missing} (has {sorted(map(str, state))})",
            "it was written by an incompatible trainer; start a new run or delete it",
        )
    return state


def load_checkpoint(path: Path, required_keys: Iterable[str] = ()) -> dict:
    """Load and verify a checkpoint (magic, version, length, SHA-256, required top-level keys).

    Tensors are mapped to CPU; move them with ``load_state_dict`` / ``.to(device)``. Any problem raises a
    one-line :class:`CheckpointError` naming the file.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(path, "file not found", "check the path passed to --resume") from None
    except IsADirectoryError:
        raise CheckpointError(path, "is a directory, not a checkpoint file", "") from None
    return decode_checkpoint(path, data, required_keys)


class CheckpointManager:
    """Rotating ``ckpt_<step:010d>.pt`` files in one directory.

    ``save`` keeps the ``keep`` newest, removes checkpoints newer than the one just saved (an abandoned
    future after resuming from an older one) and stray temp files left by a killed writer. Only the process
    that saves should use ``save``; reading (``latest``, ``load_latest``) is safe alongside it.
    """

    def __init__(self, directory: Path, keep: int = 3):
        if keep < 1:
            raise ValueError(f"keep must be >= 1, got {keep}")
        self.directory = Path(directory)
        self.keep = keep
        self.loaded: Checkpoint | None = None

    def path_for(self, step: int) -> Path:
        """The file name a checkpoint at ``step`` gets."""
        return self.directory / f"ckpt_{step:010d}.pt"

    def checkpoints(self) -> list[tuple[int, Path]]:
        """``(step, path)`` of every checkpoint file, oldest first (temp files and other names ignored)."""
        if not self.directory.is_dir():
            return []
        found = []
        for p in self.directory.iterdir():
            m = _CKPT_RE.fullmatch(p.name)
            if m and p.is_file():
                found.append((int(m.group(1)), p))
        return sorted(found)

    def latest(self) -> Path | None:
        """Path of the highest-step checkpoint file, or None; not verified (``load_latest`` verifies)."""
        ckpts = self.checkpoints()
        return ckpts[-1][1] if ckpts else None

    def save(self, step: int, state: dict) -> Path:
        """Atomically write ``state`` as the checkpoint for ``step``, then rotate; returns its path."""
        if isinstance(step, bool) or not isinstance(step, int | np.integer) or step < 0:
            raise ValueError(f"checkpoint step must be a non-negative int, got {step!r}")
        step = int(step)
        path = save_checkpoint(self.path_for(step), state)
        ckpts = self.checkpoints()
        newer = [p for s, p in ckpts if s > step]
        older = [p for s, p in ckpts if s <= step]
        stale = newer + older[: max(0, len(older) - self.keep)]
        for p in newer:
            logger.info("removing checkpoint %s: newer than the one just saved at step %d", p, step)
        for p in stale:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        for tmp in self.directory.glob(f".ckpt_*{TMP_SUFFIX}"):
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        return path

    def load_latest(self, fallback: bool = False, required_keys: Iterable[str] = ()) -> dict | None:
        """Load and return the newest checkpoint's state; None if there is none.

        A corrupted newest checkpoint raises :class:`CheckpointError` naming it, unless ``fallback=True``,
        which logs a warning and tries the next older one (raising if none loads). The file and step that
        were loaded are left in ``self.loaded`` (a :class:`Checkpoint`, None before a successful load).
        """
        required_keys = tuple(required_keys)
        errors: list[CheckpointError] = []
        for step, path in reversed(self.checkpoints()):
            try:
                state = load_checkpoint(path, required_keys)
            except CheckpointError as e:
                if not fallback:
                    raise CheckpointError(
                        path, e.problem, "delete it or resume with fallback to use the previous checkpoint"
                    ) from e
                logger.warning("skipping unloadable checkpoint: %s", e)
                errors.append(e)
                continue
            self.loaded = Checkpoint(step, path, state)
            return state
        if errors:
            raise CheckpointError(
                errors[0].path,
                f"none of the {len(errors)} checkpoints in {self.directory} loads (newest: {errors[0].problem})",
                "start a new run",
            )
        return None


def capture_rng() -> dict:
    """States of python ``random``, numpy's global RNG, torch's CPU RNG and (if available) all CUDA RNGs."""
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": np.random.get_state(legacy=False),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng(state: dict) -> None:
    """Restore RNG states captured by :func:`capture_rng` (CUDA only where saved and available)."""
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    np.random.set_state(state["numpy"])
    torch.set_rng_state(torch.as_tensor(state["torch"], dtype=torch.uint8).cpu())
    cuda = state.get("cuda")
    if cuda is not None and torch.cuda.is_available():
        n = torch.cuda.device_count()
        if len(cuda) != n:
            logger.warning("checkpoint has %d CUDA RNG states but %d devices are visible", len(cuda), n)
        for i, s in enumerate(cuda[:n]):
            torch.cuda.set_rng_state(torch.as_tensor(s, dtype=torch.uint8).cpu(), device=i)
