"""Helpers shared by test modules (import as ``from support import ...``)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable


def control_cycles(duration_s: float, control_rate_hz: float) -> int:
    """The control cycles of a headless run of ``duration_s`` (s): one at t = 0 and one every 1/rate s up to the
    end, inclusive (the runner steps at the physics rate and allows 1e-9 s of rounding)."""
    return math.floor(duration_s * control_rate_hz + 1e-9) + 1


def wait_for(predicate: Callable[[], object], timeout: float = 5.0, step: float = 0.02) -> bool:
    """Poll ``predicate`` every ``step`` s until it is truthy or ``timeout`` s pass; return its last truth value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())
