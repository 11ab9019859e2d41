"""Strict typed access to parsed TOML tables, shared by the scene and rig loaders, and safe reading of TOML files.

Every problem (a missing field, a wrong type, a bad value, an unknown key) raises the loader's
:class:`core.errors.ViewpointError` subclass with one line ``SOURCE: FIELD: what is wrong``, where FIELD is the
dotted path of the key (``robot.start_m``, ``obstacles[2].rect_m``). Unknown keys are errors, so a typo never
silently falls back to a default. Numbers may be checked against a :class:`core.limits.Limit`, so the loaders and the
live settings path share one definition of each bound.

Reading a file is bounded too: only regular files, opened so that a FIFO cannot block, at most
``MAX_TOML_BYTES``, strict UTF-8; parsing maps a nesting too deep for the parser and an out-of-memory to the same
one-line error.
"""

from __future__ import annotations

import math
import os
import re
import reprlib
import stat
import tomllib
from pathlib import Path
from typing import Any, Literal, NoReturn, Self, overload

from core.errors import ViewpointError
from core.limits import Limit, as_float

#: The default meaning "required": a missing key is an error.
MISSING: Any = object()

#: The largest TOML file read (bytes). The office scene is 3 KB; the cap keeps a stray log or image from being parsed.
MAX_TOML_BYTES = 4 * 1024 * 1024

#: The longest message a loader raises (characters); longer ones (a megabyte-long key) are cut.
MAX_MESSAGE_CHARS = 400

_UTF8_BOM = b"\xef\xbb\xbf"
#: Characters that break or hide a line: C0 and C1 controls (NEL among them) and the Unicode line separators.
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029]")


class Table:
    """Typed access to one TOML table; every problem raises a one-line ``error`` naming the source and the field.

    Subclasses set ``error`` to their loader's exception class; nested tables keep the subclass.
    """

    error: type[ViewpointError] = ViewpointError

    def __init__(self, source: str, prefix: str, data: Any):
        self.source = source
        self.prefix = prefix
        if not isinstance(data, dict):
            self.fail("", f"must be a table, got {describe(data)}")
        self.data: dict[str, Any] = dict(data)
        self.used: set[str] = set()

    def where(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix and key else (self.prefix or key)

    def fail(self, key: str, message: str) -> NoReturn:
        raise self.error(one_line(f"{self.source}: {self.where(key)}: {message}"))

    def raw(self, key: str, default: Any) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is MISSING:
                self.fail(key, "missing required field")
            return default
        return self.data[key]

    def number(
        self,
        key: str,
        default: Any = MISSING,
        *,
        positive: bool = False,
        minimum: float | None = None,
        limit: Limit | None = None,
    ) -> float:
        """A finite float; > 0 if ``positive``, >= ``minimum`` if given, inside ``limit`` if given."""
        value = self.raw(key, default)
        if value is default and default is not MISSING:
            return float(default)
        number = as_float(value)
        if number is None:
            self.fail(key, f"expected a number, got {describe(value)}")
        if limit is not None:
            self._check_limit(key, value, limit)
        elif not math.isfinite(number):
            self.fail(key, f"must be finite, got {number}")
        if positive and number <= 0.0:
            self.fail(key, f"must be > 0, got {number:g}")
        if minimum is not None and number < minimum:
            self.fail(key, f"must be >= {minimum:g}, got {number:g}")
        return number

    def integer(
        self, key: str, default: Any = MISSING, *, minimum: int | None = None, limit: Limit | None = None
    ) -> int:
        """An integer (TOML integer, not a float); >= ``minimum`` if given, inside ``limit`` if given."""
        value = self.raw(key, default)
        if value is default and default is not MISSING:
            return int(default)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"expected an integer, got {describe(value)}")
        if limit is not None:
            self._check_limit(key, value, limit)
        if minimum is not None and value < minimum:
            self.fail(key, f"must be >= {minimum}, got {value}")
        return value

    def _check_limit(self, key: str, value: object, limit: Limit) -> None:
        problem = limit.problem(value)
        if problem is not None:
            self.fail(key, problem)

    def string(self, key: str, default: Any = MISSING, *, max_length: int | None = None) -> str:
        """A string; with ``max_length``, also a single line of at most that many characters (names, titles)."""
        value = self.raw(key, default)
        if not isinstance(value, str):
            self.fail(key, f"expected a string, got {describe(value)}")
        if max_length is not None and (len(value) > max_length or _CONTROL.search(value)):
            self.fail(key, f"must be one line of at most {max_length} characters, got {describe(value)}")
        return value

    @overload
    def numbers(
        self, key: str, count: int, default: Any = ..., *, integer: Literal[False] = ..., limit: Limit | None = ...
    ) -> tuple[float, ...]: ...

    @overload
    def numbers(
        self, key: str, count: int, default: Any = ..., *, integer: Literal[True], limit: Limit | None = ...
    ) -> tuple[int, ...]: ...

    def numbers(
        self, key: str, count: int, default: Any = MISSING, *, integer: bool = False, limit: Limit | None = None
    ) -> tuple[float, ...] | tuple[int, ...]:
        """A list of exactly ``count`` numbers (integers if ``integer``), each inside ``limit`` if given."""
        value = self.raw(key, default)
        if value is default and default is not MISSING:
            return tuple(default)
        return self.vector(key, value, count, integer=integer, limit=limit)

    @overload
    def vector(
        self, key: str, value: Any, count: int, *, integer: Literal[False] = ..., limit: Limit | None = ...
    ) -> tuple[float, ...]: ...

    @overload
    def vector(
        self, key: str, value: Any, count: int, *, integer: Literal[True], limit: Limit | None = ...
    ) -> tuple[int, ...]: ...

    @overload
    def vector(
        self, key: str, value: Any, count: int, *, integer: bool, limit: Limit | None = ...
    ) -> tuple[float, ...] | tuple[int, ...]: ...

    def vector(
        self, key: str, value: Any, count: int, *, integer: bool = False, limit: Limit | None = None
    ) -> tuple[float, ...] | tuple[int, ...]:
        """``value`` (the field ``key``) as a tuple of ``count`` finite numbers, or integers if ``integer``."""
        kind = "integers" if integer else "numbers"
        if not isinstance(value, list) or len(value) != count:
            self.fail(key, f"expected a list of {count} {kind}, got {describe(value)}")
        for item in value:
            number = as_float(item)
            ok = isinstance(item, int) if integer else number is not None and math.isfinite(number)
            if isinstance(item, bool) or not ok:
                self.fail(key, f"expected a list of {count} {kind}, got {describe(value)}")
            if limit is not None and limit.problem(item) is not None:
                self.fail(key, f"each item {limit.problem(item)}")
        return tuple(int(v) for v in value) if integer else tuple(float(v) for v in value)

    @overload
    def points(
        self, key: str, *, integer: Literal[False] = ..., minimum: int = ..., maximum: int | None = ...
    ) -> tuple[tuple[float, ...], ...]: ...

    @overload
    def points(
        self, key: str, *, integer: Literal[True], minimum: int = ..., maximum: int | None = ...
    ) -> tuple[tuple[int, ...], ...]: ...

    def points(
        self, key: str, *, integer: bool = False, minimum: int = 1, maximum: int | None = None
    ) -> tuple[tuple[float, ...], ...] | tuple[tuple[int, ...], ...]:
        """A list of ``minimum``..``maximum`` ``[x, y]`` pairs; the count is checked before any pair is read."""
        value = self.raw(key, MISSING)
        if not isinstance(value, list) or len(value) < minimum:
            self.fail(key, f"expected a list of at least {minimum} [x, y] pairs, got {describe(value)}")
        if maximum is not None and len(value) > maximum:
            self.fail(key, f"at most {maximum} [x, y] pairs, got {len(value)}")
        return tuple(self.vector(f"{key}[{i}]", p, 2, integer=integer) for i, p in enumerate(value))

    def color(self, key: str, default: tuple[int, int, int]) -> tuple[int, int, int]:
        red, green, blue = self.numbers(key, 3, default, integer=True)
        if any(not 0 <= c <= 255 for c in (red, green, blue)):
            self.fail(key, f"colour components must be in 0..255, got {[red, green, blue]}")
        return red, green, blue

    @overload
    def table(self, key: str, required: Literal[True] = ...) -> Self: ...

    @overload
    def table(self, key: str, required: bool) -> Self | None: ...

    def table(self, key: str, required: bool = True) -> Self | None:
        """The sub-table ``key`` (of this table's subclass); None when it is absent and not ``required``."""
        value = self.raw(key, MISSING if required else None)
        return None if value is None else type(self)(self.source, self.where(key), value)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            self.fail(unknown[0], "unknown key" + (f" (known: {', '.join(sorted(self.used))})" if self.used else ""))


_SHORT = reprlib.Repr()
_SHORT.maxlevel = 2
_SHORT.maxlist = 4
_SHORT.maxdict = 2
_SHORT.maxstring = 36
_SHORT.maxother = 36


def describe(value: Any) -> str:
    """A short one-line rendering of a TOML value for messages: its type and a truncated repr (bounded at any depth)."""
    return f"{type(value).__name__} {_SHORT.repr(value)}"


def one_line(message: str) -> str:
    """``message`` with control characters escaped (a key may hold a newline) and cut to ``MAX_MESSAGE_CHARS``."""
    text = _CONTROL.sub(_escape, message)
    return text if len(text) <= MAX_MESSAGE_CHARS else text[: MAX_MESSAGE_CHARS - 3] + "..."


def _escape(match: re.Match[str]) -> str:
    code = ord(match.group())
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def read_toml(path: Path, error: type[ViewpointError]) -> str:
    """The text of the regular file at ``path``, or a one-line ``error`` saying why it cannot be read.

    Directories, FIFOs, devices and sockets are refused before they are read (a FIFO is opened non-blocking, so a
    path swapped for one after the check cannot block either); files over ``MAX_TOML_BYTES`` are refused without
    being read whole; the bytes must be UTF-8 without a byte-order mark (TOML is UTF-8).
    """
    try:
        _check_regular(path, os.stat(path).st_mode, error)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise error(one_line(f"{path}: file not found")) from None
    except OSError as exc:
        raise error(one_line(f"{path}: cannot read file: {exc.strerror or exc}")) from None
    with os.fdopen(fd, "rb") as f:
        # The path may have been replaced between stat and open: check what was opened.
        _check_regular(path, os.fstat(f.fileno()).st_mode, error)
        try:
            data = f.read(MAX_TOML_BYTES + 1)
        except OSError as exc:
            raise error(one_line(f"{path}: cannot read file: {exc.strerror or exc}")) from None
    if len(data) > MAX_TOML_BYTES:
        raise error(one_line(f"{path}: file is larger than the {MAX_TOML_BYTES // (1024 * 1024)} MiB limit"))
    if data.startswith(_UTF8_BOM):
        raise error(one_line(f"{path}: starts with a byte-order mark; save it as UTF-8 without BOM"))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(one_line(f"{path}: not valid UTF-8 (byte {exc.start})")) from None


def _check_regular(path: Path, mode: int, error: type[ViewpointError]) -> None:
    if not stat.S_ISREG(mode):
        kinds = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))
        kind = next((name for test, name in kinds if test(mode)), "a device")
        raise error(one_line(f"{path}: cannot read file: {kind}, expected a regular file"))


def parse_toml(text: str, source: str, error: type[ViewpointError]) -> dict[str, Any]:
    """TOML ``text`` as a dict, or a one-line ``error`` naming ``source`` when it is not valid TOML.

    The parser recurses once per nesting level, so a file of thousands of nested arrays exhausts the stack; that,
    and running out of memory, are reported like any other invalid file.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(one_line(f"{source}: not valid TOML: {exc}")) from None
    except RecursionError:
        raise error(one_line(f"{source}: not valid TOML: nested too deeply")) from None
    except MemoryError:
        raise error(one_line(f"{source}: not valid TOML: too large to parse")) from None
