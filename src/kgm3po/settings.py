"""Typed settings: one override mechanism with dotted keys, and one validation, for every config dataclass.

Every config of the project is a (frozen) dataclass with a docstring per field. ``override(cfg, {"gamma":
"0.9", "plan.horizon": 3})`` returns a copy with the fields changed, walking into nested dataclasses on
dotted keys; values given as strings (the command line's ``--set KEY=VALUE``) are parsed to the field's
type. ``validate(cfg)`` checks every field's type and, where the class declares them, its ``bounds``
(inclusive numeric ranges) and ``choices``. Every error is a ``SettingError``: one line naming the key,
what was wrong and what is allowed. This module imports nothing of the project, so every stage can use it.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import itertools
import json
import textwrap
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any

Bounds = dict[str, tuple[float | None, float | None]]
"""``field -> (low, high)``, inclusive, None for no limit; a config class declares it as ``bounds: ClassVar``."""


class SettingError(ValueError):
    """A setting that does not exist, or a value of the wrong type or out of range (one line)."""


def unknown(what: str, name: object, valid: Iterable[object], plural: str | None = None) -> SettingError:
    """The one-line error for a name that is none of ``valid``: ``unknown <what> <name>; valid <plural>: a, b``
    (``plural`` defaults to ``what`` + "s"; "" gives ``valid: a, b``). Raise it: ``raise unknown(...)``."""
    noun = f"{what}s" if plural is None else plural
    return SettingError(f"unknown {what} {name!r}; valid{' ' + noun if noun else ''}: {', '.join(map(str, valid))}")


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of the dataclass ``cls`` (and of its bases), by field name."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__[:-1]):
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, nxt in itertools.pairwise(body):
            doc = nxt.value.value if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) else None
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(doc, str):
                out[node.target.id] = inspect.cleandoc(doc)
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in out.items() if k in names}


def parse_value(raw: str) -> Any:
    """A command-line value: ``true`` / ``false``, ``none``, a JSON number or list, else the string itself."""
    low = raw.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    try:
        return json.loads(raw)
    except json.JSONDecodeError:
        return raw


def parse_pairs(pairs: list[str], flag: str = "--set") -> dict[str, Any]:
    """``["a.b=1", ...]`` -> ``{"a.b": "1", ...}`` (values stay strings; ``override`` types them)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise SettingError(f"{flag} needs KEY=VALUE, got {pair!r}")
        out[key.strip()] = raw
    return out


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _fields(cls: type) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls) if f.init}


def _type_name(tp: Any) -> str:
    if tp is bool:
        return "true or false"
    if tp is int:
        return "an integer"
    if tp is float:
        return "a number"
    if tp is str:
        return "a string"
    if tp is type(None):
        return "none"
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (tuple, list):
        return f"a list ({getattr(origin, '__name__', origin)})"
    if origin in (dict, Mapping):
        return "a mapping"
    return getattr(tp, "__name__", str(tp))


def coerce(key: str, value: Any, tp: Any) -> Any:
    """``value`` as type ``tp`` (strings parsed first); ``SettingError`` naming ``key`` if it is not one."""
    if isinstance(value, str) and tp is not str and not _accepts_str(tp):
        value = parse_value(value)
    ok, out = _convert(value, tp)
    if not ok:
        raise SettingError(f"{key}: expected {_type_name(tp)}, got {value!r}")
    return out


def _accepts_str(tp: Any) -> bool:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return any(a is str for a in typing.get_args(tp))
    return origin is typing.Literal and all(isinstance(a, str) for a in typing.get_args(tp))


def _convert(value: Any, tp: Any) -> tuple[bool, Any]:
    if tp is Any:
        return True, value
    if tp is bool:
        return isinstance(value, bool), value
    if tp is int:
        if isinstance(value, bool):
            return False, value
        if isinstance(value, float) and value.is_integer():
            return True, int(value)
        return isinstance(value, int), value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False, value
        return True, float(value)
    if tp is str:
        return isinstance(value, str), value
    if tp is type(None):
        return value is None, value
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        for arg in sorted(args, key=lambda a: a is str):  # try str last: "1.5" for float | str is a number
            ok, out = _convert(value, arg)
            if ok:
                return True, out
        return False, value
    if origin is typing.Literal:
        return value in args, value
    if origin in (tuple, list):
        if not isinstance(value, list | tuple):
            return False, value
        items = list(value)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(items) != len(args):
                return False, value
            conv = [_convert(v, a) for v, a in zip(items, args, strict=True)]
        else:
            conv = [_convert(v, args[0] if args else Any) for v in items]
        if not all(ok for ok, _ in conv):
            return False, value
        vals = [v for _, v in conv]
        return True, tuple(vals) if origin is tuple else vals
    if origin in (dict, Mapping) or tp in (dict,):
        return isinstance(value, dict), value
    if dataclasses.is_dataclass(tp):
        return isinstance(value, tp), value
    return True, value  # a type this module does not check (a callable, a custom class)


def override(cfg: Any, overrides: Mapping[str, Any] | None, what: str = "") -> Any:
    """A copy of the dataclass ``cfg`` with ``overrides`` (dotted keys into nested configs) applied, then
    validated. ``what`` names the config in errors (e.g. ``kg-m3po``)."""
    flat = {str(key): value for key, value in (overrides or {}).items()}
    return validate(_apply(cfg, flat, prefix="", what=what))


def _apply(cfg: Any, flat: dict[str, Any], prefix: str, what: str) -> Any:
    cls = type(cfg)
    fields, hints = _fields(cls), _hints(cls)
    changes: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in flat.items():
        head, dot, rest = key.partition(".")
        if head not in fields:
            valid = ", ".join(sorted(fields))
            label = f"{what} setting" if what else "setting"
            raise SettingError(
                f"unknown {label} {prefix + key!r}; valid{' under ' + prefix[:-1] if prefix else ''}: {valid}"
            )
        tp = hints[head]
        sub = getattr(cfg, head)
        if dataclasses.is_dataclass(sub) and not isinstance(sub, type):
            if dot:
                nested.setdefault(head, {})[rest] = value
            elif isinstance(value, Mapping):
                nested.setdefault(head, {}).update(value)
            else:
                raise SettingError(
                    f"{prefix + head} is a group of settings; set one of its keys, e.g. {prefix + head}.<key>"
                )
            continue
        if dot:
            raise SettingError(f"{prefix + head} has no sub-settings; use {prefix + head}=VALUE")
        changes[head] = coerce(prefix + head, value, tp)
    for head, sub_flat in nested.items():
        changes[head] = _apply(getattr(cfg, head), sub_flat, prefix=f"{prefix}{head}.", what=what)
    if not changes:
        return cfg
    try:
        return dataclasses.replace(cfg, **changes)
    except SettingError as exc:  # ``validate`` in the config's own __post_init__: keys relative to it
        raise SettingError(prefix + str(exc)) from None
    except (TypeError, ValueError) as exc:  # another check of the config's own
        raise SettingError(str(exc).splitlines()[0]) from None


def validate(cfg: Any, prefix: str = "") -> Any:
    """Check every field of the dataclass ``cfg`` (nested ones too) against its type, ``bounds`` and
    ``choices``; returns ``cfg``."""
    cls = type(cfg)
    hints = _hints(cls)
    bounds: Bounds = getattr(cls, "bounds", {})
    choices: dict[str, tuple[Any, ...]] = getattr(cls, "choices", {})
    for name in _fields(cls):
        value, key = getattr(cfg, name), prefix + name
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            validate(value, prefix=f"{key}.")
            continue
        ok, _ = _convert(value, hints[name])
        if not ok:
            raise SettingError(f"{key}: expected {_type_name(hints[name])}, got {value!r}")
        if name in bounds and isinstance(value, int | float) and not isinstance(value, bool):
            low, high = bounds[name]
            if (low is not None and value < low) or (high is not None and value > high):
                allowed = f"{'-inf' if low is None else low}..{'inf' if high is None else high}"
                raise SettingError(f"{key} = {value} is out of range; allowed {allowed}")
        if name in choices and value not in choices[name]:
            raise SettingError(f"{key} = {value!r} is not allowed; valid: {', '.join(map(str, choices[name]))}")
    return cfg
