"""Helpers of the Zenoh tests: free loopback ports, loopback-only options, a site key."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.net.envelope import KEY_ENV, Opener, Sealer, SiteKey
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


class FakeClock:
    """A wall clock (UNIX s) that moves only when told."""

    def __init__(self, t: float = 1_800_000_000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class LocalHub:
    """An in-memory bus between nodes of a test: every message is sealed by its sender's ``Sealer`` and opened by
    each subscriber's own ``Opener`` (so the envelope's rules apply), delivered at once on the publisher's thread.
    Senders in ``cut`` are not heard (a silenced or killed node)."""

    def __init__(self, clock: FakeClock, site: str = "lab", key: SiteKey = KEY) -> None:
        self.clock = clock
        self.site = site
        self.key = key
        self.routes: list[tuple[str, Any, Callable[[Any], None], Opener]] = []
        self.cut: set[str] = set()

    def bus(self, sender: str) -> LocalBus:
        return LocalBus(self, sender)


def _matches(pattern: str, key_expr: str) -> bool:
    a, b = pattern.split("/"), key_expr.split("/")
    return len(a) == len(b) and all(p in ("*", k) for p, k in zip(a, b, strict=True))


class LocalBus:
    """One sender's side of a :class:`LocalHub` (the ``app.net.robot.Transport`` protocol)."""

    def __init__(self, hub: LocalHub, sender: str) -> None:
        self.hub = hub
        self.site = hub.site
        self.sender = sender
        self.sealer = Sealer(hub.site, sender, hub.key, clock=hub.clock)
        self.openers: list[Opener] = []
        self.closed = False

    def publish(self, key_expr: str, hint: Any, value: Any, stamp: float | None = None) -> None:
        if self.closed or self.sender in self.hub.cut:
            return
        payload = self.sealer.seal(key_expr, hint, value, stamp)
        for pattern, sub_hint, callback, opener in list(self.hub.routes):
            if _matches(pattern, key_expr):
                message = opener.open(key_expr, payload, sub_hint)
                if message is not None:
                    callback(message)

    def subscribe(self, key_expr: str, hint: Any, callback: Callable[[Any], None]) -> Callable[[], None]:
        opener = Opener(self.hub.site, self.hub.key, clock=self.hub.clock)
        self.openers.append(opener)
        route = (key_expr, hint, callback, opener)
        self.hub.routes.append(route)
        return lambda: self.hub.routes.remove(route)

    @property
    def rejected(self) -> Counter[str]:
        return sum((o.rejected for o in self.openers), Counter())

    def close(self) -> None:
        self.closed = True


#: The checkout the node processes run from.
ROOT = Path(__file__).resolve().parents[1]


def node(kind: str, name: str, port: int, connect: tuple[int, ...] = (), *extra: str) -> subprocess.Popen[str]:
    """A node process on loopback with the test site's key in its environment."""
    args = [sys.executable, "-m", "app.cli", "node", kind, "--name", name, "--loopback-only",
            "--listen", endpoint(port), *(f"--connect={endpoint(p)}" for p in connect), *extra]
    env = dict(os.environ, PYTHONPATH=str(ROOT), **{KEY_ENV: KEY.secret.decode()})
    return subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(process: subprocess.Popen[str]) -> str:
    """Terminate a node process (kill it if it will not stop) and return its stderr."""
    if process.poll() is None:
        process.terminate()
    try:
        _, err = process.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        _, err = process.communicate()
    return err


