"""Helpers shared by test modules (import as ``from support import ...``)."""

from __future__ import annotations

import time
from typing import Callable


def wait_for(predicate: Callable[[], object], timeout: float = 5.0, step: float = 0.02) -> bool:
    """Poll ``predicate`` every ``step`` s until it is truthy or ``timeout`` s pass; return its last truth value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())
