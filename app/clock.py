"""Clocks for the stage threads: the wall clock, and a manual clock that moves only when a test advances it.

A ``StageThread`` reads the time with ``clock()`` and sleeps with ``wait(stop, seconds)``. On the wall clock that is
``time.monotonic`` and ``stop.wait``. On a :class:`ManualClock` every thread sleeping on it wakes exactly at its
deadline of simulated time, in deadline order, and ``advance`` returns only when every thread has finished its cycle
and gone back to sleep: runtime tests run whole seconds of the runtime without sleeping and without timing slack,
and a test can see every cycle's effect deterministically.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable


def wall_wait(stop: threading.Event, seconds: float) -> None:
    """The wall clock's sleep: until ``seconds`` pass or ``stop`` is set."""
    stop.wait(max(0.0, seconds))


class ManualClock:
    """Simulated seconds that move only through ``advance`` (from a test) or ``spend`` (from a stage thread)."""

    #: How often a sleeping thread looks at its stop event (s, real time); only matters while threads are stopping.
    STOP_POLL_S = 0.02

    def __init__(self, start: float = 0.0):
        self._t = start
        self._cond = threading.Condition()
        self._sleeping: dict[int, float] = {}  # thread ident -> deadline
        self._known: set[int] = set()  # threads that have slept on this clock and not stopped

    def __call__(self) -> float:
        return self._t

    def wait(self, stop: threading.Event, seconds: float) -> None:
        """Sleep until the clock reaches now + ``seconds`` (or ``stop`` is set)."""
        me = threading.get_ident()
        with self._cond:
            deadline = self._t + max(0.0, seconds)
            self._known.add(me)
            self._sleeping[me] = deadline
            self._cond.notify_all()
            while self._t < deadline and not stop.is_set():
                self._cond.wait(self.STOP_POLL_S)
            del self._sleeping[me]
            if stop.is_set():
                self._known.discard(me)
            self._cond.notify_all()

    def spend(self, seconds: float) -> None:
        """From inside a stage's step: that step took ``seconds`` of simulated time (to test overruns)."""
        with self._cond:
            self._t += seconds
            self._cond.notify_all()

    def _settled(self) -> bool:
        """Every known thread is asleep with a deadline still ahead."""
        return all(self._sleeping.get(k, -1.0) > self._t for k in self._known)

    def settle(self, threads: int = 0, timeout_s: float = 30.0) -> None:
        """Wait (real time) until at least ``threads`` threads sleep on this clock and every one is between cycles."""
        with self._cond:
            if not self._cond.wait_for(lambda: len(self._known) >= threads and self._settled(), timeout_s):
                raise TimeoutError(f"stage threads did not settle on the manual clock within {timeout_s:g} s")

    def advance(self, seconds: float, timeout_s: float = 30.0) -> None:
        """Move the clock ``seconds`` forward, waking each sleeper at its deadline and letting it finish its cycle."""
        target = self._t + seconds
        with self._cond:
            while True:
                if not self._cond.wait_for(self._settled, timeout_s):
                    raise TimeoutError(f"a stage thread did not finish its cycle within {timeout_s:g} s (real time)")
                due = min(self._sleeping.values(), default=math.inf)
                if due > target:
                    self._t = target
                    return
                self._t = max(self._t, due)
                self._cond.notify_all()

    def run_until(self, predicate: Callable[[], object], limit_s: float, step_s: float = 0.01) -> bool:
        """Advance in ``step_s`` steps until ``predicate()`` holds (True) or ``limit_s`` simulated seconds pass."""
        end = self._t + limit_s
        while self._t < end:
            if predicate():
                return True
            self.advance(step_s)
        return bool(predicate())
