"""Console security: no public share tunnel, loopback by default, and a control token off loopback.

viser 1.1.1 opens a public tunnel (through share.viser.studio) whenever any client sends ``ShareUrlRequest``.
``app.console.gate`` drops that message before viser sees it; ``refuse_share_tunnel`` also removes viser's own
handlers and replaces the server's ``request_share_url``, so nothing can open a tunnel even if a message got
through. Tied to viser 1.1.1's internal names (``_websock_server``, ``_messages``): pin the viser version.

viser has no authentication. Off loopback, anyone who can reach the port can watch (read-only); controls need the
token printed at start-up, entered once per browser tab. Failed attempts are rate-limited (``Access``). E-STOP is
never gated. Who may connect at all (Host, Origin) is ``app.console.gate``'s business.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable

import viser
from viser import _messages

log = logging.getLogger("viewpoint")

#: Failed token attempts allowed (from all tabs together) within ``ATTEMPT_WINDOW_S`` before unlocking pauses.
MAX_FAILED_ATTEMPTS = 5
ATTEMPT_WINDOW_S = 60.0


def _no_share_url(*_args: object, **_kwargs: object) -> None:
    """Replaces ``ViserServer.request_share_url``: a robot console never opens a public tunnel."""
    log.warning("refused a share-URL (public tunnel) request")
    return None


def refuse_share_tunnel(server: viser.ViserServer) -> None:
    """Neutralise viser's share-URL tunnel on ``server``, server side (see the module docstring)."""
    ws = server._websock_server
    for message_cls in (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect):
        ws._incoming_handlers.pop(message_cls, None)
    server.request_share_url = _no_share_url  # type: ignore[method-assign]


def is_loopback(host: str) -> bool:
    """Whether ``host`` binds only the local machine (127.0.0.0/8, ::1, localhost)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class Access:
    """Who may use the controls. On loopback everyone may; otherwise clients that entered the token.

    Unlocks and forgets come from the console's updater thread and reads from any thread: the unlocked set is a
    frozenset swapped as a whole. After ``MAX_FAILED_ATTEMPTS`` wrong tokens within ``ATTEMPT_WINDOW_S`` (all tabs
    together, so reconnecting does not reset it) every attempt is refused until the window has passed.
    """

    def __init__(self, host: str, token: str | None = None, clock: Callable[[], float] = time.monotonic):
        self.required = not is_loopback(host)
        self.token = (token or secrets.token_urlsafe(12)) if self.required else None
        self._unlocked: frozenset[int] = frozenset()
        self._failures: deque[float] = deque()
        self._clock = clock
        self._lock = threading.Lock()

    def allowed(self, client_id: int | None) -> bool:
        if not self.required:
            return True
        return client_id is not None and client_id in self._unlocked

    def locked_out_for(self) -> float:
        """Seconds until another attempt is allowed (0 when it is)."""
        with self._lock:
            self._expire()
            if len(self._failures) < MAX_FAILED_ATTEMPTS:
                return 0.0
            return self._failures[0] + ATTEMPT_WINDOW_S - self._clock()

    def unlock(self, client_id: int, token: str) -> bool:
        """Unlock the controls for ``client_id`` if ``token`` is right (constant time) and attempts are not paused."""
        if not self.required:
            return True
        assert self.token is not None
        if self.locked_out_for() > 0:
            return False
        if hmac.compare_digest(token.strip().encode(), self.token.encode()):
            self._unlocked = self._unlocked | {client_id}
            return True
        with self._lock:
            self._failures.append(self._clock())
        return False

    def forget(self, client_id: int) -> None:
        self._unlocked = self._unlocked - {client_id}

    def _expire(self) -> None:
        now = self._clock()
        while self._failures and now - self._failures[0] > ATTEMPT_WINDOW_S:
            self._failures.popleft()
