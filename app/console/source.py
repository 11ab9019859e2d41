"""What the console's view reads: a source of snapshots and what goes with them.

Two sources satisfy it: the live :class:`~app.console.session.Session` (a runtime on the wall clock) and
:class:`~app.console.replay.ReplaySource` (a recording on a replay clock). The view (``app.console.app.Console``)
draws from whichever it is given and never asks which it is; only the controls that act on a robot need a live
session.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from app.pipeline import Snapshot
from app.runtime import LoopStats
from core.scene import Scene


class EventSource(Protocol):
    """The event log as the view shows it."""

    def recent(self, count: int = ...) -> list[dict[str, Any]]:
        """The last ``count`` entries, oldest first."""
        ...


class ViewSource(Protocol):
    """Everything the view draws comes from here (read on the console's updater thread)."""

    @property
    def scene(self) -> Scene: ...

    @property
    def snapshot(self) -> Snapshot | None: ...

    @property
    def notes(self) -> tuple[str, ...]: ...

    @property
    def simulated(self) -> bool: ...

    @property
    def events(self) -> EventSource: ...

    def stats(self) -> dict[str, LoopStats]: ...

    def camera_images(self, width: int) -> dict[str, np.ndarray] | None:
        """Camera name -> RGB uint8 view ``width`` px wide with its overlays, or None when there are no cameras."""
        ...

    def refused(self, who: str, why: str) -> None:
        """The gate refused something from ``who``."""
        ...

    def start(self) -> None: ...

    def stop(self) -> None: ...
