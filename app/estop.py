"""The E-STOP latch: engaged by anyone at any moment, released only by a deliberate reset.

The latch is an object of its own, not a flag inside one runtime, so the console's session can hand the same latch
to every runtime it builds: an E-STOP pressed while a scene reloads holds the runtime that is shutting down and the
one that starts. The control stage reads ``engaged`` every cycle, before anything else, and commands zero while it is
set; no queue sits between a press and that read, so nothing queued ahead of it (or a full queue) can delay it.

A reset names the engagement it releases (``serial``): an operator who presses Reset and then, before the control
stage has applied it, E-STOP again, must not have the second press cancelled by the first's reset.

Thread safety: ``engage`` and ``reset`` take a lock; ``engaged`` reads one attribute (atomic in CPython).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class LatchState:
    """Why the latch holds: ``reason`` (one line), ``source`` (who engaged it: "operator", "bumper", ...), and the
    engagement's ``serial`` (1 for the first engagement of this latch, 2 for the next...), and ``at``, when it
    engaged (s, ``time.monotonic``)."""

    reason: str
    source: str
    serial: int
    at: float


class EStopLatch:
    """Engaged until ``reset``; engaging an engaged latch keeps the first reason (the one that stopped the robot)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state: LatchState | None = None
        self._engagements = 0

    @property
    def engaged(self) -> bool:
        return self._state is not None

    @property
    def state(self) -> LatchState | None:
        return self._state

    def engage(self, reason: str, source: str = "operator") -> bool:
        """Latch; True if this call engaged it (False if it already held)."""
        with self._lock:
            if self._state is not None:
                return False
            self._engagements += 1
            self._state = LatchState(reason, source, self._engagements, time.monotonic())
            return True

    def reset(self, serial: int | None = None) -> LatchState | None:
        """Release the engagement ``serial`` (any engagement when None); returns what held it, or None if nothing
        was released (not engaged, or engaged again since the reset was asked for)."""
        with self._lock:
            state = self._state
            if state is None or (serial is not None and state.serial != serial):
                return None
            self._state = None
            return state
