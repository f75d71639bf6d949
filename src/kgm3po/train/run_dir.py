"""Run directories: creation, atomic file writes, config.json and resume-compatibility checks.

Layout written by the trainer: ``config.json``, ``metrics.csv``, ``tensorboard/``, ``checkpoints/``,
``eval.json`` and a video. A directory counts as a run directory once it holds ``config.json``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import os
import tempfile
from collections.abc import Iterable, Mapping
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

CONFIG_NAME = "config.json"
TMP_SUFFIX = ".tmp"

_MISSING = object()


class RunDirError(ValueError):
    """A run directory or one of its JSON files is missing, corrupt or incompatible (one-line message)."""


def fsync_dir(directory: Path) -> None:
    """Flush a directory entry to disk so a rename inside it survives power loss (no-op where unsupported)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: temp file in the same directory, fsync, ``os.replace``, fsync dir.

    Readers see either the old file or the complete new one; a crash leaves at most a hidden
    ``.<name>.*.tmp`` file next to it, never a partial ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_dir(path.parent)
    return path


def _json_default(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, set | frozenset):
        return sorted(obj, key=repr)
    if isinstance(obj, enum.Enum):
        return obj.value
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serialisable")


def to_json_compatible(obj: Any) -> Any:
    """``obj`` as it reads back from JSON (tuples become lists, Paths and numpy values become plain types)."""
    return json.loads(json.dumps(obj, default=_json_default))


def write_json(path: Path, obj: Any) -> Path:
    """Atomically write ``obj`` as indented JSON (Paths, numpy values, sets, enums and dataclasses allowed)."""
    text = json.dumps(obj, indent=2, default=_json_default) + "\n"
    return atomic_write_bytes(Path(path), text.encode("utf-8"))


def read_json(path: Path) -> Any:
    """Read a JSON file, raising a one-line :class:`RunDirError` if it is missing or corrupt."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RunDirError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise RunDirError(f"{path}: is a directory, expected a JSON file") from None
    except UnicodeDecodeError:
        raise RunDirError(f"{path}: corrupt JSON (not UTF-8 text); restore or delete it") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise RunDirError(
            f"{path}: corrupt JSON (line {e.lineno} column {e.colno}: {e.msg}); restore or delete it"
        ) from None


def is_run_dir(path: Path) -> bool:
    """True if ``path`` is a directory holding ``config.json``."""
    return (Path(path) / CONFIG_NAME).is_file()


def make_run_dir(out: Path | None, name: str, root: Path = Path("runs")) -> Path:
    """Create (or reuse) a run directory and return it.

    ``out=None`` makes ``root/<name>-<YYYYmmdd-HHMMSS>`` (suffixed ``-2``, ``-3``… on a clash). An explicit
    ``out`` may be new, empty or an existing run directory (for resuming); anything else is refused.
    """
    if out is not None:
        out = Path(out)
        if out.exists():
            if not out.is_dir():
                raise ValueError(f"run directory {out} exists and is not a directory; choose another --out")
            if any(out.iterdir()) and not is_run_dir(out):
                raise ValueError(
                    f"run directory {out} is not empty and is not a run directory (no {CONFIG_NAME}); "
                    "choose another --out or empty it"
                )
        out.mkdir(parents=True, exist_ok=True)
        return out
    if not name or name in {".", ".."} or "/" in name or os.sep in name:
        raise ValueError(f"invalid run name {name!r}: must be non-empty and contain no path separator")
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for i in range(1, 10_000):
        candidate = root / (f"{name}-{stamp}" if i == 1 else f"{name}-{stamp}-{i}")
        try:
            candidate.mkdir()
        except FileExistsError:
            continue
        return candidate
    raise ValueError(f"could not create a unique run directory for {name!r} under {root}")


def save_config(run_dir: Path, config: Mapping[str, Any]) -> Path:
    """Atomically write ``run_dir/config.json``."""
    return write_json(Path(run_dir) / CONFIG_NAME, dict(config))


def load_config(run_dir: Path) -> dict:
    """Read ``run_dir/config.json``; one-line :class:`RunDirError` if missing, corrupt or not an object."""
    path = Path(run_dir) / CONFIG_NAME
    if not Path(run_dir).is_dir():
        raise RunDirError(f"{run_dir}: run directory not found")
    config = read_json(path)
    if not isinstance(config, dict):
        raise RunDirError(f"{path}: expected a JSON object, found {type(config).__name__}; restore or delete it")
    return config


def _lookup(config: Mapping[str, Any], key: str) -> Any:
    """``config[key]``, or a dotted path (``"env.task"``) into nested dicts; ``_MISSING`` if absent."""
    if key in config:
        return config[key]
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return _MISSING
        node = node[part]
    return node


def _short(value: Any, limit: int = 60) -> str:
    if value is _MISSING:
        return "<missing>"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_resume(run_dir: Path, config: Mapping[str, Any], keys_that_must_match: Iterable[str]) -> None:
    """Raise a one-line :class:`RunDirError` listing the keys whose value differs from the saved config.

    Values are compared after a JSON round trip (tuples equal lists, Paths equal strings; ``1 == 1.0`` but
    ``True != 1``); dotted keys reach into nested dicts. A key missing on one side only is a mismatch.
    """
    saved = load_config(run_dir)
    given = to_json_compatible(dict(config))
    diffs = []
    for key in keys_that_must_match:
        old, new = _lookup(saved, key), _lookup(given, key)
        if old is _MISSING and new is _MISSING:
            continue
        if old is _MISSING or new is _MISSING or old != new or isinstance(old, bool) != isinstance(new, bool):
            diffs.append(f"{key} (saved {_short(old)}, given {_short(new)})")
    if diffs:
        raise RunDirError(
            f"cannot resume {run_dir}: config differs from the saved run in {', '.join(diffs)}; "
            "resume with the same settings or start a new run with another --out"
        )
