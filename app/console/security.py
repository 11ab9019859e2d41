"""Console security: no public share tunnel, loopback by default, and a control token off loopback.

viser 1.1.1 opens a public tunnel (through share.viser.studio) whenever any client sends ``ShareUrlRequest``, and hiding
the share button does not stop a crafted message. ``refuse_share_tunnel`` replaces the server-side handlers of both
share messages, and the server's ``request_share_url`` itself, so nothing can open a tunnel. Tied to viser 1.1.1's
internal names (``_websock_server``, ``_messages``): pin the viser version.

viser has no authentication. Off loopback, anyone who can reach the port can watch (read-only); controls need the
token printed at start-up, entered once per browser tab. E-STOP is never gated.
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
import sys
import threading

import viser
from viser import _messages

#: How many refused share requests were seen (tests read it; a refusal is also printed on stderr).
_refused = 0
_refused_lock = threading.Lock()


def refused_share_requests() -> int:
    return _refused


def _refuse(client_id: int, message: object) -> None:
    global _refused
    with _refused_lock:
        _refused += 1
    print(f"viewpoint: refused a share-URL (public tunnel) request from client {client_id}", file=sys.stderr)


def _no_share_url(*_args: object, **_kwargs: object) -> None:
    """Replaces ``ViserServer.request_share_url``: a robot console never opens a public tunnel."""
    _refuse(-1, None)
    return None


def refuse_share_tunnel(server: viser.ViserServer) -> None:
    """Neutralise viser's share-URL tunnel on ``server``, server side (see the module docstring)."""
    ws = server._websock_server
    for message_cls in (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect):
        # Drop viser's own handlers (they submit request_share_url to the pool), keep a refusing one.
        ws._incoming_handlers.pop(message_cls, None)
    ws.register_handler(_messages.ShareUrlRequest, _refuse)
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

    Written by the console's updater thread (unlock) and read by callbacks; a set of ints swapped as a whole.
    """

    def __init__(self, host: str, token: str | None = None):
        self.required = not is_loopback(host)
        self.token = (token or secrets.token_urlsafe(9)) if self.required else None
        self._unlocked: frozenset[int] = frozenset()

    def allowed(self, client_id: int | None) -> bool:
        if not self.required:
            return True
        return client_id is not None and client_id in self._unlocked

    def unlock(self, client_id: int, token: str) -> bool:
        """Unlock the controls for ``client_id`` if ``token`` is right (constant-time comparison)."""
        if not self.required:
            return True
        assert self.token is not None
        if hmac.compare_digest(token.strip().encode(), self.token.encode()):
            self._unlocked = self._unlocked | {client_id}
            return True
        return False

    def forget(self, client_id: int) -> None:
        self._unlocked = self._unlocked - {client_id}
