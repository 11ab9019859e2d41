"""Every message between nodes, sealed: an HMAC-SHA256 over the site, the key, the sender, its clock and sequence.

Wire format (bytes): the 32-byte MAC, then the UTF-8 JSON of the envelope
``{"v": 1, "site": S, "key": K, "from": SENDER, "t": UNIX_S, "seq": N, "body": ...}``; ``body`` is the message
encoded by ``app.recording.codec`` from its dataclass type hints. The MAC key is derived from the site's secret
and the site name (:meth:`SiteKey.for_site`), so one secret shared by two sites still keeps them apart, and the
MAC covers the key expression, so a valid message cannot be re-published on another key (a command for one
robot replayed to another).

:class:`Opener` refuses, and counts by reason (``Opener.rejected``): oversized payloads, a bad MAC (which covers a
wrong key and every flipped byte), malformed JSON (``NaN`` and ``Infinity`` literals included), a wrong site, a
key other than the one it arrived on, a sender that is not the node the key names (for a node's own topics),
timestamps too far in the past or future, a sequence number not above the last one seen from that sender on that
key (replay), and a body that does not decode to its type or holds a non-finite number. The MAC is checked first,
with :func:`hmac.compare_digest`, so nothing of an unauthenticated message is parsed.

Sequence numbers start at the sender's wall clock in nanoseconds and count up by one, so a restarted node's first
message is above every one it sent before (no state survives a restart) and the receiver's rule stays one
comparison.
"""

from __future__ import annotations

import dataclasses
import hashlib
import hmac
import json
import math
import os
import stat
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.net.keys import Topic, check_name, is_name, parse
from app.recording.codec import decode, encode
from core.errors import ViewpointError

#: Wire format version (the envelope's ``v``).
VERSION = 1

#: Bytes of the MAC at the start of every payload (HMAC-SHA256).
MAC_BYTES = 32

#: The largest payload accepted (bytes), MAC included; a camera's reduced JPEG view is the largest message.
MAX_PAYLOAD_BYTES = 256 * 1024

#: A message stamped further in the past than this (s, on the receiver's wall clock) is refused: it is stale, or
#: a replay of a message whose sequence state was evicted. Allows for a few hundred ms of clock skew and delay.
MAX_AGE_S = 2.0

#: A message stamped further in the future than this (s) is refused: the sender's clock is off (or forged).
MAX_FUTURE_S = 1.0

#: Senders x keys whose last sequence number is kept (the oldest is forgotten beyond this; the age limit then
#: refuses its replays).
MAX_TRACKED = 4096

#: The environment variable that may hold the site's secret (instead of ``--key-file``).
KEY_ENV = "VIEWPOINT_SITE_KEY"

#: The fewest bytes a site secret may have.
MIN_SECRET_BYTES = 16

#: Topics a node publishes about itself: the sender must be the node the key names.
_OWN_TOPICS = frozenset({Topic.BEARING, Topic.VIEW, Topic.ODOMETRY, Topic.STATUS, Topic.ALIVE})


@dataclass(frozen=True, slots=True)
class SiteKey:
    """A site's shared secret (bytes, at least :data:`MIN_SECRET_BYTES`); never printed (``repr`` hides it)."""

    secret: bytes = dataclasses.field(repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.secret, bytes) or len(self.secret) < MIN_SECRET_BYTES:
            raise ViewpointError(f"site key: must be at least {MIN_SECRET_BYTES} bytes")

    def for_site(self, site: str) -> bytes:
        """The MAC key of ``site`` (32 bytes): HMAC-SHA256 of the site's name under the secret."""
        label = b"viewpoint site key " + check_name("site", site).encode()
        return hmac.new(self.secret, label, hashlib.sha256).digest()

    @classmethod
    def load(cls, path: str | Path | None, environ: dict[str, str] | None = None) -> SiteKey:
        """The key from the file ``path`` (its bytes less surrounding whitespace), else from the environment variable
        :data:`KEY_ENV`. A secret never comes from the command line (other users can read it there). A file others
        may read or write is refused, as ssh refuses such a private key. One-line ViewpointError otherwise."""
        env = os.environ if environ is None else environ
        if path is None:
            text = env.get(KEY_ENV)
            if not text:
                raise ViewpointError(f"site key: give --key-file PATH or set {KEY_ENV} (a secret of "
                                     f"{MIN_SECRET_BYTES} or more bytes, the same on every node of the site)")
            return cls(text.strip().encode())
        p = Path(path)
        try:
            mode = p.stat().st_mode
            if not stat.S_ISREG(mode):
                raise ViewpointError(f"{p}: site key: not a regular file")
            if mode & (stat.S_IRWXG | stat.S_IRWXO):
                raise ViewpointError(f"{p}: site key: readable or writable by others (chmod 600 {p})")
            return cls(p.read_bytes().strip())
        except OSError as exc:
            raise ViewpointError(f"{p}: site key: {exc.strerror or exc}") from None


@dataclass(frozen=True, slots=True)
class Message:
    """An opened message: who sent it, on their clock (``stamp``, UNIX s), its sequence number and decoded body."""

    key: str
    sender: str
    stamp: float
    seq: int
    body: Any


class Sealer:
    """Seals one sender's messages for one site (thread-safe: the sequence is taken under a lock)."""

    def __init__(self, site: str, sender: str, key: SiteKey, clock: Callable[[], float] = time.time,
                 first_seq: int | None = None) -> None:
        self.site = check_name("site", site)
        self.sender = check_name("name", sender)
        self._mac_key = key.for_site(site)
        self._clock = clock
        self._seq = time.time_ns() if first_seq is None else first_seq
        self._lock = threading.Lock()

    def seal(self, key_expr: str, hint: Any, value: Any, stamp: float | None = None) -> bytes:
        """The payload carrying ``value`` (of type ``hint``) on ``key_expr``, stamped ``stamp`` (default: now)."""
        with self._lock:
            self._seq += 1
            seq = self._seq
        t = self._clock() if stamp is None else stamp
        envelope = {"v": VERSION, "site": self.site, "key": key_expr, "from": self.sender, "t": t, "seq": seq,
                    "body": encode(value, hint)}
        text = json.dumps(envelope, separators=(",", ":"), allow_nan=False).encode()
        return hmac.new(self._mac_key, text, hashlib.sha256).digest() + text


def _no_constant(name: str) -> None:
    raise ValueError(f"non-finite literal {name}")


class Opener:
    """Opens messages of one site and refuses everything else (see the module doc); thread-safe.

    ``clock`` is the receiver's wall clock (UNIX s). ``rejected`` counts refusals by reason; ``accepted`` counts the
    rest.
    """

    def __init__(self, site: str, key: SiteKey, clock: Callable[[], float] = time.time) -> None:
        self.site = check_name("site", site)
        self._mac_key = key.for_site(site)
        self._clock = clock
        self._last: dict[tuple[str, str], int] = {}
        self._lock = threading.Lock()
        self.rejected: Counter[str] = Counter()
        self.accepted = 0

    def open(self, key_expr: str, payload: bytes, hint: Any) -> Message | None:
        """The message ``payload`` carries on ``key_expr`` with a body of type ``hint``, or None (counted) when it
        must be refused."""
        reason, message = self._open(key_expr, payload, hint)
        with self._lock:
            if reason is None:
                assert message is not None
                slot = (message.sender, key_expr)
                if message.seq <= self._last.get(slot, -1):
                    reason = "replayed"
                else:
                    self._last.pop(slot, None)  # re-insert: the dict's order is the eviction order
                    self._last[slot] = message.seq
                    while len(self._last) > MAX_TRACKED:
                        del self._last[next(iter(self._last))]
                    self.accepted += 1
                    return message
            self.rejected[reason] += 1
        return None

    def counts(self) -> tuple[Counter[str], int]:
        """(refusals by reason, accepted): a copy taken under the lock the receiving threads count under."""
        with self._lock:
            return Counter(self.rejected), self.accepted

    def _open(self, key_expr: str, payload: bytes, hint: Any) -> tuple[str | None, Message | None]:
        if not isinstance(payload, (bytes, bytearray)) or len(payload) > MAX_PAYLOAD_BYTES:
            return "oversized", None
        mac, text = bytes(payload[:MAC_BYTES]), bytes(payload[MAC_BYTES:])
        if len(mac) < MAC_BYTES or not hmac.compare_digest(mac, hmac.new(self._mac_key, text, hashlib.sha256).digest()):
            return "bad MAC", None
        try:
            envelope = json.loads(text, parse_constant=_no_constant)
        except (ValueError, RecursionError):
            return "malformed", None
        if not isinstance(envelope, dict) or envelope.get("v") != VERSION:
            return "malformed", None
        sender, t, seq = envelope.get("from"), envelope.get("t"), envelope.get("seq")
        if envelope.get("site") != self.site:
            return "wrong site", None
        if envelope.get("key") != key_expr:
            return "wrong key", None
        if not is_name(sender) or isinstance(seq, bool) or not isinstance(seq, int):
            return "malformed", None
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            return "malformed", None
        parts = parse(self.site, key_expr)
        if parts is None or (parts[2] in _OWN_TOPICS and parts[1] != sender):
            return "wrong sender", None
        now = self._clock()
        if t < now - MAX_AGE_S:
            return "too old", None
        if t > now + MAX_FUTURE_S:
            return "from the future", None
        try:
            body = decode(envelope.get("body"), hint)
        except (ValueError, TypeError, KeyError, RecursionError):
            return "malformed", None
        if not _finite(body):
            return "non-finite", None
        return None, Message(key_expr, sender, float(t), seq, body)


def _finite(value: Any) -> bool:
    """Whether every float in ``value`` (a decoded message: dataclasses, tuples, dicts) is finite."""
    if isinstance(value, float):
        return math.isfinite(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return all(_finite(getattr(value, f.name)) for f in dataclasses.fields(value))
    if isinstance(value, (tuple, list)):
        return all(_finite(v) for v in value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    return True
