"""core/toml_fields.py: typed, bounded access to TOML tables and bounded reading of TOML files."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.errors import ViewpointError
from core.limits import Limit
from core.toml_fields import (
    MAX_MESSAGE_CHARS,
    MAX_TOML_BYTES,
    Table,
    describe,
    one_line,
    parse_toml,
    read_toml,
)


class ProbeError(ViewpointError):
    """The loader error class the tests' tables raise."""


class Probe(Table):
    error = ProbeError


def table(**data: object) -> Probe:
    return Probe("probe.toml", "t", data)


GAIN = Limit(0.05, 1.5, "m/s")


def test_a_message_names_the_source_and_the_dotted_field() -> None:
    with pytest.raises(ProbeError, match=r"^probe.toml: t.x: missing required field$"):
        table().number("x")
    with pytest.raises(ProbeError, match=r"^probe.toml: t.sub.y: missing required field$"):
        table(sub={}).table("sub").number("y")


def test_defaults_are_returned_when_the_key_is_absent() -> None:
    t = table()
    assert t.number("x", 0.5) == 0.5 and t.integer("n", 3) == 3 and t.string("s", "d") == "d"
    assert t.numbers("v", 2, (1.0, 2.0)) == (1.0, 2.0)
    assert t.table("sub", required=False) is None


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_number_must_be_finite(value: float) -> None:
    with pytest.raises(ProbeError, match="t.x: must be finite"):
        table(x=value).number("x")


@pytest.mark.parametrize("value", ["0.5", True, None, [0.5], {"a": 1}])
def test_a_number_must_be_a_number(value: object) -> None:
    with pytest.raises(ProbeError, match="t.x: expected a number, got "):
        table(x=value).number("x")


def test_positive_and_minimum() -> None:
    with pytest.raises(ProbeError, match="t.x: must be > 0, got 0"):
        table(x=0.0).number("x", positive=True)
    with pytest.raises(ProbeError, match="t.x: must be >= 1, got 0.5"):
        table(x=0.5).number("x", minimum=1.0)
    with pytest.raises(ProbeError, match="t.n: must be >= 1, got 0"):
        table(n=0).integer("n", minimum=1)


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_a_limited_number_is_accepted_if_and_only_if_inside_its_limit(value: float) -> None:
    inside = math.isfinite(value) and GAIN.minimum <= value <= GAIN.maximum
    try:
        got = table(c=value).number("c", limit=GAIN)
    except ProbeError as exc:
        assert not inside and str(exc).startswith("probe.toml: t.c: must be a finite number in [0.05, 1.5] m/s, got ")
    else:
        assert inside and got == value


def test_an_int_beyond_float_range_is_refused_not_raised() -> None:
    with pytest.raises(ProbeError, match=r"t.c: must be a finite number in \[0.05, 1.5\] m/s, got inf"):
        table(c=10**400).number("c", limit=GAIN)


def test_an_integer_must_be_an_int() -> None:
    for value in (2.0, True, "2"):
        with pytest.raises(ProbeError, match="t.n: expected an integer, got "):
            table(n=value).integer("n")
    with pytest.raises(ProbeError, match=r"t.n: must be an integer in \[1, 500\], got 501"):
        table(n=501).integer("n", limit=Limit(1, 500, "", integer=True))


def test_a_limited_string_is_one_short_line() -> None:
    assert table(s="ok").string("s", max_length=5) == "ok"
    for value in ("toolong", "a\nb", "tab\there"):
        with pytest.raises(ProbeError, match="t.s: must be one line of at most 5 characters"):
            table(s=value).string("s", max_length=5)


def test_vectors_check_count_type_finiteness_and_limits() -> None:
    assert table(v=[1, 2.5]).numbers("v", 2) == (1.0, 2.5)
    assert table(v=[1, 2]).numbers("v", 2, integer=True) == (1, 2)
    for value in ([1.0], [1.0, 2.0, 3.0], [1.0, math.nan], [1.0, True], "12", [1, 2.5]):
        with pytest.raises(ProbeError, match="t.v: expected a list of 2 "):
            table(v=value).numbers("v", 2, integer=value == [1, 2.5])
    with pytest.raises(ProbeError, match=r"t.v: each item must be a finite number in \[0.05, 1.5\] m/s, got 2"):
        table(v=[1.0, 2.0]).numbers("v", 2, limit=GAIN)


def test_points_count_is_checked_before_the_pairs_are_read() -> None:
    assert table(p=[[1, 2], [3, 4]]).points("p") == ((1.0, 2.0), (3.0, 4.0))
    with pytest.raises(ProbeError, match="t.p: at most 2 .x, y. pairs, got 3"):
        table(p=[[1, 2], [3, 4], "not a pair"]).points("p", maximum=2)
    with pytest.raises(ProbeError, match=r"t.p\[1\]: expected a list of 2 numbers"):
        table(p=[[1, 2], [3]]).points("p")
    with pytest.raises(ProbeError, match="t.p: expected a list of at least 1"):
        table(p=[]).points("p")


def test_colours_are_bytes() -> None:
    assert table(c=[1, 2, 3]).color("c", (0, 0, 0)) == (1, 2, 3)
    with pytest.raises(ProbeError, match="t.c: colour components must be in 0..255"):
        table(c=[0, 0, 256]).color("c", (0, 0, 0))


def test_sub_tables_keep_the_subclass_and_refuse_non_tables() -> None:
    assert isinstance(table(sub={"a": 1}).table("sub"), Probe)
    with pytest.raises(ProbeError, match="t.sub: must be a table, got int 3"):
        table(sub=3).table("sub")


def test_unknown_keys_are_errors_listing_the_known_ones() -> None:
    t = table(a=1, b=2)
    t.integer("a")
    with pytest.raises(ProbeError, match=r"^probe.toml: t.b: unknown key \(known: a\)$"):
        t.finish()


def test_describe_is_short_for_any_value() -> None:
    deep: list[object] = []
    for _ in range(10_000):
        deep = [deep]
    assert len(describe(deep)) < 80
    assert len(describe(list(range(1_000_000)))) < 80
    assert len(describe("x" * 1_000_000)) < 80
    assert describe(3) == "int 3"


@given(st.text())
def test_one_line_is_one_bounded_line(message: str) -> None:
    line = one_line(message)
    assert len(line.splitlines()) <= 1 and "\n" not in line and "\r" not in line
    assert len(line) <= MAX_MESSAGE_CHARS


def test_one_line_escapes_control_characters_and_keeps_unicode() -> None:
    assert one_line("a\nb\tc\x00 é ◁") == "a\\x0ab\\x09c\\x00 é ◁"
    assert one_line("nel\x85 ls\u2028 ps\u2029") == "nel\\x85 ls\\u2028 ps\\u2029"


def test_a_table_message_is_one_line_whatever_the_key() -> None:
    with pytest.raises(ProbeError) as info:
        table(**{"evil\nkey": 1}).finish()
    assert "\n" not in str(info.value) and "evil\\x0akey" in str(info.value)


def test_read_toml_reads_a_regular_utf8_file(tmp_path: Path) -> None:
    path = tmp_path / "ok.toml"
    path.write_text('name = "◁"\n', encoding="utf-8")
    assert read_toml(path, ProbeError) == 'name = "◁"\n'


def test_read_toml_refuses_what_is_not_a_regular_file(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(ProbeError, match="fifo: cannot read file: a FIFO, expected a regular file"):
        read_toml(fifo, ProbeError)
    with pytest.raises(ProbeError, match="cannot read file: a device, expected a regular file"):
        read_toml(Path("/dev/zero"), ProbeError)
    with pytest.raises(ProbeError, match="cannot read file: a directory, expected a regular file"):
        read_toml(tmp_path, ProbeError)
    with pytest.raises(ProbeError, match="absent.toml: file not found"):
        read_toml(tmp_path / "absent.toml", ProbeError)


def test_read_toml_caps_the_size(tmp_path: Path) -> None:
    exact = tmp_path / "exact.toml"
    exact.write_bytes(b"#" * MAX_TOML_BYTES)
    assert len(read_toml(exact, ProbeError)) == MAX_TOML_BYTES
    over = tmp_path / "over.toml"
    over.write_bytes(b"#" * (MAX_TOML_BYTES + 1))
    with pytest.raises(ProbeError, match="over.toml: file is larger than the 4 MiB limit"):
        read_toml(over, ProbeError)


def test_read_toml_wants_utf8_without_a_bom(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(b"a = 1\n\xc3\x28")
    with pytest.raises(ProbeError, match=r"bad.toml: not valid UTF-8 \(byte 6\)"):
        read_toml(path, ProbeError)
    path.write_bytes(b"\xef\xbb\xbfa = 1\n")
    with pytest.raises(ProbeError, match="starts with a byte-order mark"):
        read_toml(path, ProbeError)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("a = " + "[" * 5000 + "]" * 5000, "src: not valid TOML: nested too deeply"),
        ("a = " + "{b = " * 5000 + "1" + "}" * 5000, "src: not valid TOML: nested too deeply"),
        ("a = = 1", "src: not valid TOML: "),
    ],
    ids=["arrays", "inline tables", "syntax"],
)
def test_parse_toml_maps_every_failure_to_one_line(text: str, expected: str) -> None:
    with pytest.raises(ProbeError) as info:
        parse_toml(text, "src", ProbeError)
    assert str(info.value).startswith(expected) and "\n" not in str(info.value)


def test_parse_toml_returns_the_document() -> None:
    assert parse_toml("a = 1\n[b]\nc = [1.5]\n", "src", ProbeError) == {"a": 1, "b": {"c": [1.5]}}
