"""Strict typed access to parsed TOML tables, shared by the scene and rig loaders.

Every problem (a missing field, a wrong type, a bad value, an unknown key) raises the loader's
:class:`core.errors.ViewpointError` subclass with one line ``SOURCE: FIELD: what is wrong``, where FIELD is the
dotted path of the key (``robot.start_m``, ``obstacles[2].rect_m``). Unknown keys are errors, so a typo never
silently falls back to a default.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from core.errors import ViewpointError

#: The default meaning "required": a missing key is an error.
MISSING = object()


class Table:
    """Typed access to one TOML table; every problem raises a one-line ``error`` naming the source and the field.

    Subclasses set ``error`` to their loader's exception class; nested tables keep the subclass.
    """

    error: type[ViewpointError] = ViewpointError

    def __init__(self, source: str, prefix: str, data: Any):
        self.source = source
        self.prefix = prefix
        if not isinstance(data, dict):
            self.fail("", f"must be a table, got {type(data).__name__}")
        self.data = dict(data)
        self.used: set[str] = set()

    def where(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix and key else (self.prefix or key)

    def fail(self, key: str, message: str) -> None:
        raise self.error(f"{self.source}: {self.where(key)}: {message}")

    def raw(self, key: str, default: Any) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is MISSING:
                self.fail(key, "missing required field")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = MISSING, *, positive: bool = False, minimum: float | None = None):
        value = self.raw(key, default)
        if value is default and default is not MISSING:
            return default
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"expected a number, got {describe(value)}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(key, f"must be finite, got {value}")
        if positive and value <= 0.0:
            self.fail(key, f"must be > 0, got {value:g}")
        if minimum is not None and value < minimum:
            self.fail(key, f"must be >= {minimum:g}, got {value:g}")
        return value

    def integer(self, key: str, default: Any = MISSING, *, minimum: int | None = None) -> int:
        value = self.raw(key, default)
        if value is default and default is not MISSING:
            return default
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"expected an integer, got {describe(value)}")
        if minimum is not None and value < minimum:
            self.fail(key, f"must be >= {minimum}, got {value}")
        return value

    def string(self, key: str, default: Any = MISSING) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            self.fail(key, f"expected a string, got {describe(value)}")
        return value

    def numbers(self, key: str, count: int, default: Any = MISSING, *, integer: bool = False) -> tuple:
        value = self.raw(key, default)
        if value is default and default is not MISSING:
            return default
        return self.vector(key, value, count, integer=integer)

    def vector(self, key: str, value: Any, count: int, *, integer: bool = False) -> tuple:
        kind = "integers" if integer else "numbers"
        if not isinstance(value, list) or len(value) != count:
            self.fail(key, f"expected a list of {count} {kind}, got {describe(value)}")
        for item in value:
            ok = isinstance(item, int) if integer else isinstance(item, (int, float))
            if isinstance(item, bool) or not ok or (not integer and not math.isfinite(item)):
                self.fail(key, f"expected a list of {count} {kind}, got {describe(value)}")
        return tuple(int(v) for v in value) if integer else tuple(float(v) for v in value)

    def points(self, key: str, *, integer: bool = False, minimum: int = 1) -> tuple:
        value = self.raw(key, MISSING)
        if not isinstance(value, list) or len(value) < minimum:
            self.fail(key, f"expected a list of at least {minimum} [x, y] pairs, got {describe(value)}")
        return tuple(self.vector(f"{key}[{i}]", p, 2, integer=integer) for i, p in enumerate(value))

    def color(self, key: str, default: tuple[int, int, int]) -> tuple[int, int, int]:
        value = self.numbers(key, 3, default, integer=True)
        if any(not 0 <= c <= 255 for c in value):
            self.fail(key, f"colour components must be in 0..255, got {list(value)}")
        return value

    def table(self, key: str, required: bool = True) -> "Table | None":
        value = self.raw(key, MISSING if required else None)
        return None if value is None else type(self)(self.source, self.where(key), value)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            self.fail(unknown[0], "unknown key" + (f" (known: {', '.join(sorted(self.used))})" if self.used else ""))


def describe(value: Any) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def read_toml(path: Path, error: type[ViewpointError]) -> str:
    """The text of the file at ``path``, or a one-line ``error`` saying why it cannot be read."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read file: {exc.__class__.__name__}: {exc}") from None


def parse_toml(text: str, source: str, error: type[ViewpointError]) -> dict[str, Any]:
    """TOML ``text`` as a dict, or a one-line ``error`` naming ``source`` when it is not valid TOML."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML: {exc}") from None
