"""The envelope (app/net/envelope.py): what a receiver accepts and everything it must refuse."""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
import stat

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from zenoh_support import KEY

from app.net.envelope import MAX_AGE_S, MAX_FUTURE_S, MAX_PAYLOAD_BYTES, Opener, Sealer, SiteKey
from app.net.keys import Kind, Topic, key
from app.net.messages import RobotOrder
from core.errors import ViewpointError
from core.messages import Bearing, Command

NOW = 1_800_000_000.0
BEARING_KEY = key("lab", Kind.CAMERA, "stationary", Topic.BEARING)
COMMAND_KEY = key("lab", Kind.ROBOT, "robot", Topic.COMMAND)
B = Bearing("stationary", (1.0, 2.0), 0.5, NOW, 0.9)


def clock() -> float:
    return NOW


def pair(site: str = "lab", sender: str = "stationary", k: SiteKey = KEY) -> tuple[Sealer, Opener]:
    return Sealer(site, sender, k, clock=clock), Opener("lab", KEY, clock=clock)


def test_a_sealed_message_opens_to_what_was_sent() -> None:
    sealer, opener = pair()
    message = opener.open(BEARING_KEY, sealer.seal(BEARING_KEY, Bearing | None, B), Bearing | None)
    assert message is not None
    assert (message.body, message.sender, message.stamp) == (B, "stationary", NOW)
    none = opener.open(BEARING_KEY, sealer.seal(BEARING_KEY, Bearing | None, None), Bearing | None)
    assert none is not None and none.body is None
    assert opener.accepted == 2 and not opener.rejected


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_any_flipped_byte_is_refused(data: st.DataObject) -> None:
    sealer, opener = pair()
    payload = bytearray(sealer.seal(BEARING_KEY, Bearing | None, B))
    index = data.draw(st.integers(0, len(payload) - 1))
    flip = data.draw(st.integers(1, 255))
    payload[index] ^= flip
    assert opener.open(BEARING_KEY, bytes(payload), Bearing | None) is None
    assert opener.rejected["bad MAC"] == 1


@settings(max_examples=50, deadline=None)
@given(st.binary(min_size=16, max_size=64))
def test_a_wrong_key_is_refused(secret: bytes) -> None:
    assume(secret != KEY.secret)
    sealer = Sealer("lab", "stationary", SiteKey(secret), clock=clock)
    opener = Opener("lab", KEY, clock=clock)
    assert opener.open(BEARING_KEY, sealer.seal(BEARING_KEY, Bearing | None, B), Bearing | None) is None
    assert opener.rejected["bad MAC"] == 1


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=400))
def test_garbage_is_refused_without_raising(payload: bytes) -> None:
    opener = Opener("lab", KEY, clock=clock)
    assert opener.open(BEARING_KEY, payload, Bearing | None) is None
    assert sum(opener.rejected.values()) == 1


def forge(body: object, raw: bytes | None = None, **envelope: object) -> bytes:
    """A payload with a valid MAC around an envelope with ``body`` and fields changed by ``envelope`` (or around
    the bytes ``raw``): what a key holder (a buggy node) could send."""
    fields = {"v": 1, "site": "lab", "key": BEARING_KEY, "from": "stationary", "t": NOW, "seq": 5, "body": body}
    fields.update(envelope)
    text = json.dumps(fields).encode() if raw is None else raw
    return hmac.new(KEY.for_site("lab"), text, hashlib.sha256).digest() + text


GOOD_BODY = {"camera": "stationary", "origin": [1.0, 2.0], "bearing": 0.5, "stamp": NOW, "score": 1.0}


@pytest.mark.parametrize(("payload", "reason"), [
    (forge(GOOD_BODY, raw=b'{"v": 1, "t": NaN}'), "malformed"),
    (forge(GOOD_BODY, raw=b"[" * 100_000), "malformed"),
    (forge(GOOD_BODY, raw=b"\xff\xfe not json"), "malformed"),
    (forge(GOOD_BODY, v=2), "malformed"),
    (forge(GOOD_BODY, site="other"), "wrong site"),
    (forge(GOOD_BODY, key=key("lab", Kind.CAMERA, "robot", Topic.BEARING)), "wrong key"),
    (forge(GOOD_BODY, **{"from": "robot"}), "wrong sender"),
    (forge(GOOD_BODY, **{"from": 7}), "malformed"),
    (forge(GOOD_BODY, seq="5"), "malformed"),
    (forge(GOOD_BODY, seq=True), "malformed"),
    (forge(GOOD_BODY, t="now"), "malformed"),
    (forge(GOOD_BODY, t=1e400), "malformed"),
    (forge(GOOD_BODY, t=NOW - MAX_AGE_S - 0.01), "too old"),
    (forge(GOOD_BODY, t=NOW + MAX_FUTURE_S + 0.01), "from the future"),
    (forge(GOOD_BODY | {"bearing": "NaN"}), "non-finite"),
    (forge(GOOD_BODY | {"origin": [1.0, "Infinity"]}), "non-finite"),
    (forge(GOOD_BODY | {"bearing": "0.5"}), "malformed"),
    (forge(GOOD_BODY | {"bearing": True}), "malformed"),
    (forge(GOOD_BODY | {"origin": [1.0]}), "malformed"),
    (forge({"camera": "stationary"}), "malformed"),
    (forge([1, 2, 3]), "malformed"),
    (b"\0" * (MAX_PAYLOAD_BYTES + 1), "oversized"),
    (b"short", "bad MAC"),
])
def test_a_keyholder_s_bad_message_is_refused_and_counted(payload: bytes, reason: str) -> None:
    opener = Opener("lab", KEY, clock=clock)
    assert opener.open(BEARING_KEY, payload, Bearing | None) is None
    assert opener.rejected == {reason: 1}


def test_the_good_forgery_is_accepted() -> None:
    """The reference for the table above: the same forge with nothing wrong opens (so each row fails for its
    reason alone)."""
    message = Opener("lab", KEY, clock=clock).open(BEARING_KEY, forge(GOOD_BODY), Bearing | None)
    assert message is not None and message.body == Bearing("stationary", (1.0, 2.0), 0.5, NOW, 1.0)


def test_a_replayed_or_older_sequence_is_refused_and_a_restarted_sender_is_not() -> None:
    sealer, opener = pair()
    first = sealer.seal(BEARING_KEY, Bearing | None, B)
    second = sealer.seal(BEARING_KEY, Bearing | None, B)
    assert opener.open(BEARING_KEY, second, Bearing | None) is not None
    assert opener.open(BEARING_KEY, second, Bearing | None) is None  # the same again
    assert opener.open(BEARING_KEY, first, Bearing | None) is None  # an older one
    assert opener.rejected == {"replayed": 2}
    restarted = Sealer("lab", "stationary", KEY, clock=clock)  # a new process: its sequence starts at its clock
    assert opener.open(BEARING_KEY, restarted.seal(BEARING_KEY, Bearing | None, B), Bearing | None) is not None


def test_sequences_are_per_sender_and_key() -> None:
    opener = Opener("lab", KEY, clock=clock)
    a = Sealer("lab", "console", KEY, clock=clock, first_seq=100)
    b = Sealer("lab", "other", KEY, clock=clock, first_seq=0)
    assert opener.open(COMMAND_KEY, a.seal(COMMAND_KEY, RobotOrder, RobotOrder(Command.stop(NOW))), RobotOrder)
    assert opener.open(COMMAND_KEY, b.seal(COMMAND_KEY, RobotOrder, RobotOrder(Command.stop(NOW))), RobotOrder)


def test_a_message_sealed_for_another_site_is_refused_even_with_the_same_secret() -> None:
    other = key("other", Kind.CAMERA, "stationary", Topic.BEARING)
    sealer = Sealer("other", "stationary", KEY, clock=clock)
    opener = Opener("lab", KEY, clock=clock)
    assert opener.open(other, sealer.seal(other, Bearing | None, B), Bearing | None) is None
    assert opener.open(BEARING_KEY, sealer.seal(BEARING_KEY, Bearing | None, B), Bearing | None) is None
    assert opener.rejected == {"bad MAC": 2}


def test_sealing_refuses_a_non_finite_stamp() -> None:
    sealer, _ = pair()
    with pytest.raises(ValueError):
        sealer.seal(BEARING_KEY, Bearing | None, B, stamp=math.nan)


def test_site_key_sources(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "site.key"
    path.write_bytes(b"  a-secret-of-enough-bytes \n")
    os.chmod(path, stat.S_IRUSR | stat.S_IWUSR)
    assert SiteKey.load(path).secret == b"a-secret-of-enough-bytes"
    assert SiteKey.load(None, {"VIEWPOINT_SITE_KEY": "another-secret-long-enough"}).secret.startswith(b"another")
    assert "secret" not in repr(SiteKey.load(path)).replace("SiteKey", "")
    os.chmod(path, 0o644)
    with pytest.raises(ViewpointError, match="readable or writable by others"):
        SiteKey.load(path)
    for bad, match in ((None, "give --key-file"), (tmp_path / "missing", "No such file"), (tmp_path, "regular")):
        with pytest.raises(ViewpointError, match=match):
            SiteKey.load(bad, {})
    with pytest.raises(ViewpointError, match="at least 16 bytes"):
        SiteKey.load(None, {"VIEWPOINT_SITE_KEY": "short"})
