"""Frozen dataclasses to JSON and back, and the JSON Schema of each, from their type hints alone.

The project's own recorded messages (``viewpoint.*``) are the pipeline's messages as they are: a ``Snapshot`` less
its arrays, the bearings, the estimate. Deriving the encoding, the decoding and the schema from the same type hints
keeps the three in step when a message gains a field, and makes a decoded message equal to the one encoded
(floats are written with ``repr``, which round-trips exactly; tuples come back as tuples, enums as enums).

JSON has no NaN or infinity, and Foxglove's parser refuses them, so a non-finite float is written as the string
``"NaN"``, ``"Infinity"`` or ``"-Infinity"`` (the schema's float type allows exactly those three strings).

Supported hints: ``bool``, ``int``, ``float``, ``str``, ``None``, enums (by value), ``tuple[X, Y]``, ``tuple[X, ...]``,
``dict[str, X]``, unions (``X | None``) and frozen dataclasses of those. Anything else is a ``TypeError`` when the
schema is built, so an unsupported field fails the recorder's tests rather than a recording.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import types
import typing
from collections.abc import Callable
from typing import Any, Union

#: Non-finite floats as JSON strings (JSON's own grammar has no spelling for them).
NON_FINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}

FLOAT_SCHEMA: dict[str, Any] = {"anyOf": [{"type": "number"}, {"enum": list(NON_FINITE)}]}


def _float_out(value: float) -> float | str:
    value = float(value)
    if math.isfinite(value):
        return value
    return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")


def _float_in(value: Any) -> float:
    if isinstance(value, str):
        return NON_FINITE[value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"expected a number, got {type(value).__name__}")
    return float(value)


@functools.cache
def _fields(cls: type, exclude: frozenset[str]) -> tuple[tuple[str, Any], ...]:
    """A dataclass's (name, resolved type hint) pairs, less ``exclude`` (cached: resolving hints is slow)."""
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name]) for f in dataclasses.fields(cls) if f.name not in exclude)


@functools.cache
def _defaulted(cls: type) -> frozenset[str]:
    """The names of a dataclass's fields that have a default (or a default factory)."""
    return frozenset(f.name for f in dataclasses.fields(cls)
                     if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING)


@functools.cache
def _options(hint: Any) -> tuple[Any, ...] | None:
    """The non-None members of a union hint, or None when ``hint`` is not a union."""
    if typing.get_origin(hint) not in (Union, types.UnionType):
        return None
    return tuple(a for a in typing.get_args(hint) if a is not type(None))


def encode(value: Any, hint: Any, exclude: frozenset[str] = frozenset()) -> Any:
    """``value`` (of type ``hint``) as JSON-ready data; ``exclude`` names top-level dataclass fields left out."""
    return _encoder(hint, exclude)(value)


@functools.cache
def _encoder(hint: Any, exclude: frozenset[str] = frozenset()) -> Callable[[Any], Any]:
    """The encoding function of ``hint``, built once per hint (the recorder encodes every cycle: no dispatch on
    the type hints at run time)."""
    options = _options(hint)
    if options is not None:
        return _union_encoder(options)
    if hint is float:
        return _float_out
    if hint in (bool, int, str):
        return typing.cast(Callable[[Any], Any], hint)
    if hint is type(None):
        return lambda value: None
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return lambda value: value.value
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        parts = tuple((name, _encoder(h)) for name, h in _fields(hint, exclude))
        return lambda value: {name: part(getattr(value, name)) for name, part in parts}
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            item = _encoder(args[0])
            return lambda value: [item(v) for v in value]
        items = tuple(_encoder(a) for a in args)
        return lambda value: [part(v) for part, v in zip(items, value, strict=True)]
    if origin is dict:
        item = _encoder(args[1])
        return lambda value: {str(k): item(v) for k, v in value.items()}
    raise TypeError(f"cannot encode type {hint}")


def _union_encoder(options: tuple[Any, ...]) -> Callable[[Any], Any]:
    parts = tuple((option, _encoder(option)) for option in options)

    def encode_union(value: Any) -> Any:
        if value is None:
            return None
        for option, part in parts:
            if _matches(value, option):
                return part(value)
        raise TypeError(f"{value!r} matches none of {options}")

    return encode_union


def _matches(value: Any, hint: Any) -> bool:
    origin = typing.get_origin(hint) or hint
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, origin)


def decode(data: Any, hint: Any, exclude: frozenset[str] = frozenset(), **extra: Any) -> Any:
    """The value of type ``hint`` that ``data`` encodes; ``extra`` fills the excluded fields of a dataclass.

    Raises ``ValueError`` or ``TypeError`` (``KeyError`` for a missing field) when ``data`` does not fit ``hint``.
    """
    options = _options(hint)
    if options is not None:
        if data is None:
            return None
        errors = []
        for option in options:
            try:
                return decode(data, option)
            except (ValueError, TypeError, KeyError) as exc:
                errors.append(exc)
        raise ValueError(f"fits none of {hint}: {errors[0] if errors else 'no option'}")
    if hint is float:
        return _float_in(data)
    if hint is bool:
        if not isinstance(data, bool):
            raise ValueError(f"expected a boolean, got {type(data).__name__}")
        return data
    if hint is int:
        if isinstance(data, bool) or not isinstance(data, int):
            raise ValueError(f"expected an integer, got {type(data).__name__}")
        return data
    if hint is str:
        if not isinstance(data, str):
            raise ValueError(f"expected a string, got {type(data).__name__}")
        return data
    if hint is type(None):
        if data is not None:
            raise ValueError("expected null")
        return None
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return hint(data)
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if not isinstance(data, dict):
            raise ValueError(f"expected an object for {hint.__name__}")
        # A field added to a dataclass with a default after a file was written reads as that default (a Snapshot of
        # before ``observers`` existed); a missing field without one is a KeyError.
        optional = _defaulted(hint)
        values = {name: decode(data[name], h) for name, h in _fields(hint, exclude)
                  if name in data or name not in optional}
        return hint(**values, **extra)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple:
        if not isinstance(data, list):
            raise ValueError("expected an array")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(decode(v, args[0]) for v in data)
        if len(data) != len(args):
            raise ValueError(f"expected {len(args)} items, got {len(data)}")
        return tuple(decode(v, a) for v, a in zip(data, args, strict=True))
    if origin is dict:
        if not isinstance(data, dict):
            raise ValueError("expected an object")
        return {k: decode(v, args[1]) for k, v in data.items()}
    raise TypeError(f"cannot decode type {hint}")


def schema(hint: Any, exclude: frozenset[str] = frozenset(), title: str | None = None) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of what :func:`encode` writes for ``hint``."""
    if _options(hint) is not None:
        return {"anyOf": [schema(a) for a in typing.get_args(hint)]}
    if hint is float:
        return dict(FLOAT_SCHEMA)
    simple = {bool: "boolean", int: "integer", str: "string", type(None): "null"}
    if hint in simple:
        return {"type": simple[hint]}
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return {"enum": [m.value for m in hint]}
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        fields = _fields(hint, exclude)
        out: dict[str, Any] = {
            "title": title or hint.__name__,
            "type": "object",
            "properties": {name: schema(h) for name, h in fields},
            "required": [name for name, _ in fields],
            "additionalProperties": False,
        }
        return out
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": schema(args[0])}
        return {"type": "array", "prefixItems": [schema(a) for a in args], "items": False,
                "minItems": len(args), "maxItems": len(args)}
    if origin is dict and args and args[0] is str:
        return {"type": "object", "additionalProperties": schema(args[1])}
    raise TypeError(f"no JSON schema for type {hint}")
