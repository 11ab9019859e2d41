"""The console's one choke point for everything a client sends: the handshake, and every message after it.

viser 1.1.1 trusts its clients: it applies any GUI prop a client names (``removed``, ``update_cb``, ``disabled``,
``min``...), enforces no min/max on values, checks neither ``Origin`` nor ``Host``, and accepts 50 MB messages at any
rate. A console that drives a robot cannot, so every connection to a console passes through a :class:`Gate`:

* **Handshake** (HTTP and websocket alike). The ``Host`` header must name this machine in a way DNS rebinding cannot
  fake: an IP literal, ``localhost``, this machine's host name, or a name given with ``--allow-host``; anything else
  gets 403. For the websocket, the ``Origin`` header decides the connection's :class:`Standing`: the console's own
  origin (same scheme, host and port as ``Host``, compared exactly after parsing) or an ``--allow-origin`` origin
  gets ``CONTROL``; no ``Origin`` at all (a script, not a browser page) gets ``READ_ONLY``; any other origin, ``null``
  included, is refused with 403. Off loopback, ``CONTROL`` still needs the token per tab (``Access``).
* **Messages.** Only an allow-list of message types is delivered (camera, GUI value, button hold, scene pointer);
  everything else is dropped (share-URL requests are counted and refused). A GUI update may carry only ``value``,
  and only a value valid for that control: the right type, finite, inside its range, one of its options; a refused
  value is answered with a notification and the control's true value. Controls have a :class:`Role`: ``ESTOP``
  (never rate-limited), ``ALWAYS`` (the token field), ``VIEW`` (a tab's own layer choices) and ``CONTROL``
  (everything else, the default, so a new control is gated unless it is declared otherwise). Malformed or
  oversized (> 1 MiB) messages close that one
  connection with one log line.
* **Load.** Each connection has token buckets (GUI and pointer messages; camera messages separately). Messages over
  the rate are dropped; a connection that keeps sending what is dropped or refused is closed. E-STOP presses are
  never rate-limited (anything else sent to E-STOP is).

How it hooks into viser: :func:`gated_server` builds the ``ViserServer`` while the gate is *pending*; viser's
background thread calls ``websockets.asyncio.server.serve`` through ``viser.infra._infra``'s module global
``websockets``, which is replaced (once) by a proxy whose ``serve`` adds our ``process_request`` and ``max_size`` for
the pending gate. viser reads each connection's messages in ``_infra._message_consumer``; that module global is
replaced (once) by :func:`_gated_consumer`, which handles connections our handshake admitted and leaves any other
viser server alone. ``tests/app/test_gate.py`` fails if viser's code stops having this shape (pin viser).
"""

from __future__ import annotations

import enum
import ipaddress
import logging
import math
import socket
import threading
import time
import weakref
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

import viser
from viser import _messages
from viser.infra import _infra
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

log = logging.getLogger("viewpoint")

#: Client messages are small (a GUI value, a camera pose); anything larger is an attack or a bug.
MAX_MESSAGE_BYTES = 1 << 20
#: GUI and pointer messages per second per connection, sustained and burst. A browser sends a few per second, a
#: slider drag a few tens.
MESSAGE_RATE_HZ = 40.0
MESSAGE_BURST = 80.0
#: Camera messages per second per connection (a browser sends one per rendered frame while the view moves).
CAMERA_RATE_HZ = 60.0
CAMERA_BURST = 120.0
#: A connection that has had this many messages dropped or refused within ``FLOOD_WINDOW_S`` is closed.
FLOOD_STRIKES = 400
FLOOD_WINDOW_S = 5.0
#: Longest text a client may put in a text field (characters).
MAX_TEXT = 512
#: At most one refusal notification per connection per this many seconds (a flood must not become a flood back).
NOTIFY_EVERY_S = 1.0


class Standing(enum.Enum):
    """What a connection may do, from its handshake."""

    CONTROL = "control"  # the console's own page (or an allowed origin): may use controls (token off loopback)
    READ_ONLY = "read-only"  # no Origin header: may watch and press E-STOP
    REFUSED = "refused"


class Role(enum.Enum):
    """Who may change a control."""

    ESTOP = "estop"  # every connection that is not refused, never rate-limited
    ALWAYS = "always"  # every connection that is not refused: the token field and unlock button
    VIEW = "view"  # a tab's own view preferences: every connection that is not refused
    CONTROL = "control"  # CONTROL standing and (off loopback) the token


class TokenBucket:
    """``rate`` tokens per second up to ``burst``; ``take`` spends one if there is one."""

    def __init__(self, rate: float, burst: float, clock: Callable[[], float] = time.monotonic):
        self.rate, self.burst, self.clock = rate, burst, clock
        self.tokens = burst
        self.stamp = clock()

    def take(self) -> bool:
        now = self.clock()
        self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


@dataclass
class Peer:
    """One admitted connection: its standing and load state. Written only on viser's event loop."""

    gate: Gate
    standing: Standing
    why: str
    remote: str
    messages: TokenBucket = field(default_factory=lambda: TokenBucket(MESSAGE_RATE_HZ, MESSAGE_BURST))
    cameras: TokenBucket = field(default_factory=lambda: TokenBucket(CAMERA_RATE_HZ, CAMERA_BURST))
    strikes: deque[float] = field(default_factory=deque)
    notified_at: float = -math.inf
    client_id: int | None = None


# ---- origin and host policy ------------------------------------------------------------------------------------


def _split_host(value: str) -> tuple[str, int | None] | None:
    """``host[:port]`` (IPv6 in brackets) -> (lower-case host, port or None); None when it does not parse."""
    try:
        parts = urlsplit(f"//{value.strip()}")
        host, port = parts.hostname, parts.port
    except ValueError:
        return None
    if not host or parts.username is not None or parts.path or parts.query or parts.fragment:
        return None
    return host.lower(), port


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
        return True
    except ValueError:
        return False


@dataclass(frozen=True)
class OriginPolicy:
    """Which ``Host`` and ``Origin`` headers a console accepts (see the module docstring).

    ``allowed_hosts``: extra host names (exact, case-insensitive) that may appear in ``Host``, e.g. the name of a
    TLS reverse proxy in front of the console. ``allowed_origins``: extra origins (``scheme://host[:port]``) that get
    ``CONTROL``, compared exactly after parsing (``https://robot.lab`` does not admit
    ``https://robot.lab.evil.example``).
    """

    allowed_hosts: frozenset[str] = frozenset()
    allowed_origins: frozenset[tuple[str, str, int]] = frozenset()

    @staticmethod
    def build(allowed_hosts: tuple[str, ...] = (), allowed_origins: tuple[str, ...] = ()) -> OriginPolicy:
        names = {"localhost"}
        for name in (socket.gethostname(), socket.getfqdn()):
            if name:
                names.add(name.lower())
        names.update(h.strip().lower() for h in allowed_hosts if h.strip())
        origins = set()
        for text in allowed_origins:
            parsed = _parse_origin(text)
            if parsed is None:
                raise ValueError(f"--allow-origin {text!r}: expected scheme://host[:port]")
            origins.add(parsed)
        return OriginPolicy(frozenset(names), frozenset(origins))

    def host_refusal(self, host_header: str | None) -> str | None:
        """Why a ``Host`` header is refused, or None when it names this machine."""
        if not host_header:
            return "no Host header"
        split = _split_host(host_header)
        if split is None:
            return f"malformed Host header {host_header[:80]!r}"
        host = split[0]
        if _is_ip(host) or host in self.allowed_hosts:
            return None
        return f"Host {host[:80]!r} is not this console's name (DNS rebinding?); add it with --allow-host"

    def standing(self, host_header: str | None, origin: str | None) -> tuple[Standing, str]:
        """The standing of a websocket handshake with these headers, and why."""
        refusal = self.host_refusal(host_header)
        if refusal is not None:
            return Standing.REFUSED, refusal
        if origin is None:
            return Standing.READ_ONLY, "no Origin header (not a browser page): read-only"
        parsed = _parse_origin(origin)
        if parsed is None:
            return Standing.REFUSED, f"Origin {origin[:80]!r} is not a web origin"
        if parsed in self.allowed_origins:
            return Standing.CONTROL, "allowed origin"
        split = _split_host(host_header or "")
        assert split is not None  # host_refusal passed
        host, port = split
        scheme, ohost, oport = parsed
        if scheme == "http" and ohost == host and oport == (port if port is not None else 80):
            return Standing.CONTROL, "same origin"
        return Standing.REFUSED, f"foreign Origin {origin[:80]!r}"


def _parse_origin(text: str) -> tuple[str, str, int] | None:
    """``scheme://host[:port]`` -> (scheme, host, port with the scheme's default); None if it is anything else."""
    try:
        parts = urlsplit(text.strip())
        host, port = parts.hostname, parts.port
    except ValueError:
        return None
    if parts.scheme not in ("http", "https") or not host or parts.path not in ("", "/") or parts.query:
        return None
    if parts.username is not None or parts.fragment:
        return None
    return parts.scheme, host.lower(), port if port is not None else (443 if parts.scheme == "https" else 80)


# ---- value validation ------------------------------------------------------------------------------------------


def value_refusal(handle: Any, value: Any) -> str | None:
    """Why ``value`` is not a valid value for the viser input ``handle`` (None when it is). Unknown kinds refuse."""
    if isinstance(handle, viser.GuiButtonHandle):
        return None if isinstance(value, bool) else f"a button press is true or false, got {type(value).__name__}"
    if isinstance(handle, (viser.GuiSliderHandle, viser.GuiNumberHandle)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"expected a number, got {type(value).__name__}"
        if not math.isfinite(value):
            return f"must be finite, got {value}"
        lo, hi = handle.min, handle.max
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            return f"must be in [{lo:g}, {hi:g}], got {value:g}"
        if isinstance(handle.value, int) and not float(value).is_integer():
            return f"must be a whole number, got {value:g}"
        return None
    if isinstance(handle, viser.GuiDropdownHandle):
        if not isinstance(value, str) or value not in handle.options:
            return f"not one of the choices: {str(value)[:40]!r}"
        return None
    if isinstance(handle, viser.GuiCheckboxHandle):
        return None if isinstance(value, bool) else f"expected true or false, got {type(value).__name__}"
    if isinstance(handle, viser.GuiTextHandle):
        if not isinstance(value, str):
            return f"expected text, got {type(value).__name__}"
        if len(value) > MAX_TEXT:
            return f"text longer than {MAX_TEXT} characters"
        if any(ord(ch) < 32 and ch not in "\t" for ch in value):
            return "text with control characters"
        return None
    return f"{type(handle).__name__} accepts no client input here"


# ---- the gate --------------------------------------------------------------------------------------------------


class Gate:
    """Admission and message policy of one console's viser server (see the module docstring).

    ``may_control(client_id)`` is the token check (``Access.allowed``); ``on_refused(client_id, message)`` and
    ``on_estop_message`` let the console report. ``refused_share_requests`` counts share-URL requests.
    """

    def __init__(
        self,
        policy: OriginPolicy,
        may_control: Callable[[int | None], bool],
        on_refused: Callable[[int | None, str], None] = lambda cid, why: None,
    ):
        self.policy = policy
        self.may_control = may_control
        self.on_refused = on_refused
        self.server: viser.ViserServer | None = None
        self.roles: dict[str, Role] = {}
        self.refused_share_requests = 0
        self.refused_handshakes = 0
        self.dropped = 0
        self._lock = threading.Lock()

    # ---- roles (any thread)

    def declare(self, handle: Any, role: Role) -> None:
        with self._lock:
            self.roles[handle._impl.uuid] = role

    def forget(self, handles: list[Any]) -> None:
        with self._lock:
            for h in handles:
                self.roles.pop(h._impl.uuid, None)

    # ---- handshake (event loop)

    def process_request(self, connection: Any, request: Request) -> Response | None:
        """websockets' ``process_request``: 403 for a refused Host (any request) or Origin (websocket upgrades)."""
        headers = request.headers
        hosts, origins = headers.get_all("Host"), headers.get_all("Origin")
        host = hosts[0] if len(hosts) == 1 else None  # none, or several: refused (a proxy or client that lies)
        upgrade = "websocket" in ",".join(headers.get_all("Upgrade")).lower()
        if len(origins) > 1:
            standing, why = Standing.REFUSED, "several Origin headers"
        elif upgrade:
            standing, why = self.policy.standing(host, origins[0] if origins else None)
        else:
            refusal = self.policy.host_refusal(host)
            standing, why = (Standing.REFUSED, refusal) if refusal else (Standing.READ_ONLY, "http")
        if standing is Standing.REFUSED:
            self.refused_handshakes += 1
            self.on_refused(None, f"connection refused from {_remote(connection)}: {why}")
            return Response(403, "Forbidden", Headers({"Content-Type": "text/plain"}),
                            f"viewpoint console: refused: {why}\n".encode())
        if upgrade:
            _PEERS[connection] = Peer(self, standing, why, _remote(connection))
        return None

    # ---- messages (event loop)

    def admit(self, peer: Peer, message: Any) -> bool:
        """Whether ``message`` from ``peer`` is delivered to viser."""
        kind = type(message)
        if kind is _messages.ViewerCameraMessage:
            return peer.cameras.take() or self._drop(peer)
        if kind is _messages.GuiUpdateMessage:
            return self._gui_update(peer, message)
        if not peer.messages.take():
            return self._drop(peer)
        if kind is _messages.GuiButtonHoldMessage:
            handle = self._handle(peer, message.uuid)
            if handle is None or not isinstance(handle, viser.GuiButtonHandle):
                return False
            if not (isinstance(message.frequency, (int, float)) and math.isfinite(message.frequency)):
                return self._refuse(peer, "button hold with a non-finite frequency")
            return self._may(peer, self._role(message.uuid)) or self._refuse(peer, "controls need the token")
        if kind is _messages.ScenePointerMessage:
            if not self._may(peer, Role.CONTROL):
                return self._refuse(peer, "map edits need control")
            return _finite_pointer(message) or self._refuse(peer, "a scene pointer event with non-finite numbers")
        if kind is _messages.ShareUrlRequest:
            self.refused_share_requests += 1
            return self._refuse(peer, "share-URL (public tunnel) request refused")
        return self._refuse(peer, f"message type {kind.__name__} is not accepted from clients")

    def _gui_update(self, peer: Peer, message: Any) -> bool:
        role = self._role(message.uuid)
        updates = message.updates
        press = role is Role.ESTOP and updates == {"value": True}
        if not press and not peer.messages.take():
            return self._drop(peer)  # an E-STOP press is never rate-limited; anything else sent to it is
        if not isinstance(updates, dict) or set(updates) != {"value"}:
            keys = sorted(map(str, updates)) if isinstance(updates, dict) else type(updates).__name__
            return self._refuse(peer, f"GUI update with props {keys}: clients may change only 'value'")
        handle = self._handle(peer, message.uuid)
        if handle is None:
            return False  # a control that no longer exists (a panel rebuilt): nothing to do
        if not self._may(peer, role):
            return self._refuse(peer, f"{_label(handle)}: controls need the token" if peer.standing is
                                Standing.CONTROL else f"{_label(handle)}: this connection is read-only")
        refusal = value_refusal(handle, updates["value"])
        if refusal is not None:
            self._resync(peer, handle)
            return self._refuse(peer, f"{_label(handle)}: {refusal}", notify=True)
        return True

    def _role(self, uuid: str) -> Role:
        return self.roles.get(uuid, Role.CONTROL)

    def _may(self, peer: Peer, role: Role) -> bool:
        if peer.standing is Standing.REFUSED:
            return False
        if role is not Role.CONTROL:
            return True
        return peer.standing is Standing.CONTROL and self.may_control(peer.client_id)

    def _handle(self, peer: Peer, uuid: Any) -> Any:
        """The input handle ``uuid`` names, among the server's controls and this client's own; None if neither."""
        server = self.server
        if server is None or not isinstance(uuid, str):
            return None
        handle = server.gui._gui_input_handle_from_uuid.get(uuid)
        if handle is None and peer.client_id is not None:
            client = server._connected_clients.get(peer.client_id)
            if client is not None:
                handle = client.gui._gui_input_handle_from_uuid.get(uuid)
        return None if handle is None or handle._impl.removed else handle

    def _resync(self, peer: Peer, handle: Any) -> None:
        """Send the refused control's true value back to the tab that sent the bad one."""
        server = self.server
        client = server._connected_clients.get(peer.client_id) if server and peer.client_id is not None else None
        if client is not None and not isinstance(handle, viser.GuiButtonHandle):
            client._websock_connection.queue_message(
                _messages.GuiUpdateMessage(handle._impl.uuid, {"value": handle.value})
            )

    def _refuse(self, peer: Peer, why: str, notify: bool = False) -> bool:
        now = time.monotonic()
        self._strike(peer, now)
        if now - peer.notified_at >= NOTIFY_EVERY_S:
            peer.notified_at = now
            self.on_refused(peer.client_id, why)
            server = self.server
            client = server._connected_clients.get(peer.client_id) if server and peer.client_id is not None else None
            if notify and client is not None:
                client.add_notification("Refused", why, color="red", auto_close_seconds=6.0)
        return False

    def _drop(self, peer: Peer) -> bool:
        self.dropped += 1
        return self._refuse(peer, "message rate limit: messages dropped")

    @staticmethod
    def _strike(peer: Peer, now: float) -> None:
        """Count a dropped or refused message; a legitimate tab makes a handful, a hostile one hundreds."""
        peer.strikes.append(now)
        while peer.strikes and now - peer.strikes[0] > FLOOD_WINDOW_S:
            peer.strikes.popleft()

    def flooding(self, peer: Peer) -> bool:
        return len(peer.strikes) >= FLOOD_STRIKES


def _label(handle: Any) -> str:
    return str(getattr(handle, "label", "") or "control")


def _remote(connection: Any) -> str:
    try:
        host, port = connection.remote_address[:2]
        return f"{host}:{port}"
    except (AttributeError, TypeError, ValueError):
        return "?"


def _finite_pointer(message: Any) -> bool:
    """A pointer event's numbers (ray, screen positions) are all finite."""
    numbers: list[Any] = []
    for name in ("ray_origin", "ray_direction"):
        value = getattr(message, name, None)
        if value is not None:
            numbers.extend(value)
    for pos in getattr(message, "screen_pos", ()) or ():
        numbers.extend(pos)
    try:
        return all(math.isfinite(float(x)) for x in numbers)
    except (TypeError, ValueError):
        return False


# ---- the hooks into viser (installed once) ---------------------------------------------------------------------

#: Connections our handshake admitted, with their state (entries vanish with the connection).
_PEERS: weakref.WeakKeyDictionary[Any, Peer] = weakref.WeakKeyDictionary()
#: The gate of the server being built (viser's thread calls ``serve`` while ``gated_server`` holds ``_BUILDING``).
_pending: list[Gate | None] = [None]
_BUILDING = threading.Lock()
_original_consumer = _infra._message_consumer
_real_websockets = _infra.websockets


class _ServerModule:
    """Stands in for ``websockets.asyncio.server`` inside viser: ``serve`` adds the pending gate's hooks."""

    def __getattr__(self, name: str) -> Any:
        return getattr(_real_websockets.asyncio.server, name)

    @staticmethod
    def serve(*args: Any, **kwargs: Any) -> Any:
        gate = _pending[0]
        if gate is not None:
            inner = kwargs.get("process_request")

            def process_request(connection: Any, request: Request) -> Any:
                refused = gate.process_request(connection, request)
                if refused is not None or inner is None:
                    return refused
                return inner(connection, request)

            kwargs["process_request"] = process_request
            kwargs["max_size"] = MAX_MESSAGE_BYTES
        return _real_websockets.asyncio.server.serve(*args, **kwargs)


class _AsyncioPackage:
    server = _ServerModule()

    def __getattr__(self, name: str) -> Any:
        return getattr(_real_websockets.asyncio, name)


class _WebsocketsPackage:
    """Stands in for the ``websockets`` package inside ``viser.infra._infra`` only."""

    asyncio = _AsyncioPackage()

    def __getattr__(self, name: str) -> Any:
        return getattr(_real_websockets, name)


async def _gated_consumer(websocket: Any, handle_message: Callable[[Any], None], message_class: Any) -> None:
    """viser's per-connection read loop, with the gate in front of ``handle_message`` (see the module docstring)."""
    peer = _PEERS.get(websocket)
    if peer is None:
        await _original_consumer(websocket, handle_message, message_class)
        return
    gate = peer.gate
    while True:
        raw = await websocket.recv()
        if peer.client_id is None:
            peer.client_id = _client_id(gate, websocket)
        try:
            if not isinstance(raw, bytes):
                raise TypeError("text frame")
            message = message_class.deserialize(raw)
        except Exception as exc:
            gate.on_refused(peer.client_id, f"malformed message from {peer.remote}: {type(exc).__name__}; closed")
            await websocket.close(1003, "malformed message")
            return
        if gate.admit(peer, message):
            handle_message(message)
        elif gate.flooding(peer):
            gate.on_refused(peer.client_id, f"connection {peer.remote} closed: it kept flooding")
            await websocket.close(1008, "rate limit")
            return


def _client_id(gate: Gate, websocket: Any) -> int | None:
    server = gate.server
    if server is None:
        return None
    for cid, conn in list(server._websock_server._live_connections.items()):
        if conn is websocket:
            return int(cid)
    return None


def _install() -> None:
    if not isinstance(_infra.websockets, _WebsocketsPackage):
        _infra.websockets = _WebsocketsPackage()  # type: ignore[assignment]
    _infra._message_consumer = _gated_consumer


def gated_server(gate: Gate, **kwargs: Any) -> viser.ViserServer:
    """A ``viser.ViserServer(**kwargs)`` whose every connection passes ``gate``."""
    _install()
    with _BUILDING:
        _pending[0] = gate
        try:
            server = viser.ViserServer(**kwargs)
        finally:
            _pending[0] = None
    gate.server = server
    return server
