"""Zenoh sessions and the ``Bus`` every node talks through: sealed publishing, opened subscribing.

Sessions are peers (no router needed on a LAN) with explicit endpoints: ``listen`` and ``connect`` are Zenoh
locators (``tcp/HOST:PORT``). Multicast scouting and gossip are always off: peers find each other only through the
endpoints they are given, so nothing is sent to a multicast group and a node reaches only the hosts named. With
``loopback_only`` (tests, benchmarks) every endpoint must be a ``tcp/127.x.y.z`` address, checked before the
session opens (:func:`session_config_json` raises otherwise).
"""

from __future__ import annotations

import ipaddress
import json
import logging
import threading
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from app.net.envelope import Message, Opener, Sealer, SiteKey
from core.errors import ViewpointError

log = logging.getLogger("viewpoint.net")


@dataclass(frozen=True, slots=True)
class NetOptions:
    """Where a node's session listens and connects (Zenoh locators), its site and key, and whether every endpoint
    must be on loopback."""

    site: str
    key: SiteKey
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    loopback_only: bool = False


def check_endpoint(endpoint: str, loopback_only: bool) -> str:
    """``endpoint`` if it is a ``tcp/HOST:PORT`` locator (and, with ``loopback_only``, HOST is a loopback IP);
    else a one-line ViewpointError."""
    proto, sep, rest = endpoint.partition("/")
    host, colon, port = rest.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if proto != "tcp" or not sep or not colon or not port.isdigit() or not 0 < int(port) < 65536 or not host:
        raise ViewpointError(f"endpoint {endpoint[:60]!r}: expected tcp/HOST:PORT")
    if loopback_only:
        try:
            loopback = ipaddress.ip_address(host).is_loopback
        except ValueError:
            loopback = False  # a host name could resolve anywhere
        if not loopback:
            raise ViewpointError(f"endpoint {endpoint[:60]!r}: not a loopback address (loopback only)")
    return endpoint


def session_config_json(options: NetOptions) -> dict[str, str]:
    """The Zenoh configuration entries (path -> JSON5 value) of a session for ``options``: peer mode, explicit
    endpoints, no multicast scouting, no gossip."""
    listen = [check_endpoint(e, options.loopback_only) for e in options.listen]
    connect = [check_endpoint(e, options.loopback_only) for e in options.connect]
    return {
        "mode": json.dumps("peer"),
        "scouting/multicast/enabled": "false",
        "scouting/gossip/enabled": "false",
        "listen/endpoints": json.dumps(listen),
        "connect/endpoints": json.dumps(connect),
    }


def open_session(options: NetOptions) -> Any:
    """An open Zenoh session for ``options``; a one-line ViewpointError when Zenoh is not installed or will not
    open (a port in use, a bad endpoint)."""
    try:
        import zenoh
    except ImportError:
        raise ViewpointError("zenoh: not installed (pip install 'viewpoint-control[zenoh]')") from None
    config = zenoh.Config()
    for path, value in session_config_json(options).items():
        config.insert_json5(path, value)
    try:
        return zenoh.open(config)
    except Exception as exc:  # zenoh.ZError and whatever the binding raises for a bad locator
        raise ViewpointError(f"zenoh: cannot open a session ({str(exc).splitlines()[0][:120] if str(exc) else exc})") \
            from None


class Bus:
    """One node's session with its sealer and openers: ``publish`` seals, ``subscribe`` opens.

    Each subscription has an ``Opener`` of its own (its own sequence record: two subscriptions matching one key
    both receive each message once); ``rejected`` and ``accepted`` add them up. Callbacks run on Zenoh's threads;
    they must be short and only store what they received. ``close`` closes the session (idempotent).
    """

    def __init__(self, options: NetOptions, sender: str) -> None:
        self.site = options.site
        self.sealer = Sealer(options.site, sender, options.key)
        self._key = options.key
        self._openers: list[Opener] = []
        self._session = open_session(options)
        self._publishers: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._closed = False

    def publish(self, key_expr: str, hint: Any, value: Any, stamp: float | None = None) -> None:
        """Seal ``value`` (of type ``hint``) and put it on ``key_expr``; dropped once the bus is closed."""
        payload = self.sealer.seal(key_expr, hint, value, stamp)
        with self._lock:
            if self._closed:
                return
            publisher = self._publishers.get(key_expr)
            if publisher is None:
                publisher = self._publishers[key_expr] = self._session.declare_publisher(key_expr)
            publisher.put(payload)

    def subscribe(self, key_expr: str, hint: Any, callback: Callable[[Message], None]) -> Callable[[], None]:
        """Call ``callback`` with every message on ``key_expr`` (wildcards allowed) that opens with a body of type
        ``hint``; refused ones are only counted (``rejected``, which keeps them after the subscription ends).
        Returns the function that ends the subscription."""
        opener = Opener(self.site, self._key)

        def received(sample: Any) -> None:
            message = opener.open(str(sample.key_expr), sample.payload.to_bytes(), hint)
            if message is not None:
                try:
                    callback(message)
                except Exception:  # a callback's bug must not kill Zenoh's thread: log it, keep receiving
                    log.exception("zenoh: callback for %s failed", key_expr)

        with self._lock:
            if self._closed:
                return _nothing
            self._openers.append(opener)
            subscriber = self._session.declare_subscriber(key_expr, received)

        def unsubscribe() -> None:
            with self._lock:
                if not self._closed:
                    subscriber.undeclare()

        return unsubscribe

    @property
    def rejected(self) -> Counter[str]:
        """Messages refused by every subscription, by reason."""
        return sum((o.counts()[0] for o in list(self._openers)), Counter())

    @property
    def accepted(self) -> int:
        """Messages every subscription accepted."""
        return sum(o.counts()[1] for o in list(self._openers))

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        try:
            self._session.close()
        except Exception:  # closing a session whose peers have gone is not an error worth raising
            log.debug("zenoh: session close failed", exc_info=True)


def _nothing() -> None:
    """The unsubscribe of a subscription a closed bus never made."""


def endpoints(text: Sequence[str]) -> tuple[str, ...]:
    """Endpoints from repeatable flags, each possibly comma-separated."""
    return tuple(e.strip() for item in text for e in item.split(",") if e.strip())
