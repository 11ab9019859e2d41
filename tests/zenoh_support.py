"""Helpers of the Zenoh tests: free loopback ports, loopback-only options, a site key."""

from __future__ import annotations

import socket

from app.net.envelope import SiteKey
from app.net.session import NetOptions

#: A site secret for tests (32 bytes).
KEY = SiteKey(b"0123456789abcdef0123456789abcdef")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def options(listen: int, connect: tuple[int, ...] = (), site: str = "lab", key: SiteKey = KEY) -> NetOptions:
    """Loopback-only options listening on ``listen`` and connecting to ``connect``."""
    return NetOptions(site, key, (endpoint(listen),), tuple(endpoint(p) for p in connect), loopback_only=True)
