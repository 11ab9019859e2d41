"""The event log: every operator action, mode change, E-STOP, settings change, refused input, link loss and fault.

One JSON object per line, appended to ``runs/<run>/events.jsonl`` (the run directory the recording shares, see
``app.recording.run``) and flushed per line, so a crash or a
``kill -9`` loses at most the line being written. Each entry has ``t`` (UTC ISO 8601 with microseconds), ``mono``
(s on the monotonic clock since the log was opened, for ordering and intervals), ``kind`` (one of ``EventKind``) and
the entry's own fields. The last ``RECENT`` entries are kept in memory for the console's event panel.

Writers are any thread (viser's event loop, the control stage, the console's updater); a lock keeps lines whole. A
log that cannot write (disk full, directory removed) keeps its in-memory entries, reports the failure once on the
``viewpoint`` logger and records it as an entry, so the console still shows what happened. Listeners
(``subscribe``) see every entry after it is written: the recorder copies them to its ``/events`` topic.
"""

from __future__ import annotations

import datetime as _dt
import enum
import json
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

log = logging.getLogger("viewpoint")

#: How many entries the console can show without reading the file.
RECENT = 200


class EventKind(enum.StrEnum):
    """What an entry is about. The value is what the file says."""

    SESSION = "session"  # log opened / closed, scene loaded, runtime started
    OPERATOR = "operator"  # an operator action (start, stop, teleop, edit, save, load, unlock)
    MODE = "mode"  # tracking, teleop or idle changed
    ESTOP = "estop"  # E-STOP engaged
    RESET = "reset"  # E-STOP reset
    SETTINGS = "settings"  # a settings change applied: old -> new
    REFUSED = "refused"  # an input refused: bad value, wrong sender, rate limit, foreign origin
    LINK = "link"  # the robot link lost or back
    FAULT = "fault"  # a fault: a refused command, a bumper, a stage error, a log write failure


def _jsonable(value: Any) -> Any:
    """Entry fields as JSON: enums by value, non-finite floats as strings (JSON has no NaN), tuples as lists."""
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


class EventLog:
    """Appends entries to ``path`` (or only keeps them in memory when ``path`` is None)."""

    def __init__(self, path: Path | None = None):
        self.path = path
        self._lock = threading.Lock()
        self._recent: deque[dict[str, Any]] = deque(maxlen=RECENT)
        self._mono0 = time.monotonic()
        self._file: IO[str] | None = None
        self._failed = False
        self._listeners: list[Callable[[dict[str, Any]], None]] = []
        if path is not None:
            self._open(path)

    def record(self, kind: EventKind, message: str, **fields: Any) -> dict[str, Any]:
        """Append one entry (``message`` is the one-line human text); returns the entry as written."""
        entry = {
            "t": _dt.datetime.now(_dt.UTC).isoformat(timespec="microseconds"),
            "mono": round(time.monotonic() - self._mono0, 6),
            "kind": kind.value,
            "message": message,
            **{k: _jsonable(v) for k, v in fields.items()},
        }
        line = json.dumps(entry, ensure_ascii=False)
        with self._lock:
            self._recent.append(entry)
            if self._file is not None:
                try:
                    self._file.write(line + "\n")
                    self._file.flush()
                except (OSError, ValueError) as exc:
                    self._fail(exc)
            listeners = tuple(self._listeners)
        for listener in listeners:  # outside the lock: a listener may itself record
            listener(entry)
        return entry

    def subscribe(self, listener: Callable[[dict[str, Any]], None]) -> None:
        """Call ``listener(entry)`` after every entry from now on, on the thread that recorded it (the recorder
        uses it); it must not block."""
        with self._lock:
            self._listeners.append(listener)

    def unsubscribe(self, listener: Callable[[dict[str, Any]], None]) -> None:
        with self._lock:
            if listener in self._listeners:
                self._listeners.remove(listener)

    def move_to(self, path: Path) -> None:
        """Append from now on to ``path`` (a new run directory's log, after a scene load); entries in memory stay."""
        with self._lock:
            self._close_file()
            self.path = path
            self._failed = False
            self._open(path)

    def recent(self, count: int = RECENT) -> list[dict[str, Any]]:
        """The last ``count`` entries, oldest first."""
        with self._lock:
            items = list(self._recent)
        return items[-count:] if count > 0 else []

    def close(self) -> None:
        with self._lock:
            self._close_file()

    def _open(self, path: Path) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = path.open("a", encoding="utf-8")
        except OSError as exc:
            self._fail(exc)

    def _close_file(self) -> None:
        if self._file is not None:
            try:
                self._file.close()
            except OSError:
                pass
            self._file = None

    def _fail(self, exc: Exception) -> None:
        """Called with the lock held (or from __init__): stop writing, say so once, keep the entries in memory."""
        self._file = None
        if not self._failed:
            self._failed = True
            log.error("event log %s cannot be written (%s: %s); keeping entries in memory", self.path,
                      type(exc).__name__, exc)
            self._recent.append({"t": _dt.datetime.now(_dt.UTC).isoformat(timespec="microseconds"),
                                 "mono": round(time.monotonic() - self._mono0, 6), "kind": EventKind.FAULT.value,
                                 "message": f"event log not written: {type(exc).__name__}: {exc}"})


def session_dir(root: Path, scene_name: str, now: _dt.datetime | None = None) -> Path:
    """``root/<UTC time>-<scene>``: one folder per console or headless session (names safe for any filesystem)."""
    stamp = (now or _dt.datetime.now(_dt.UTC)).strftime("%Y%m%dT%H%M%S.%fZ")
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in scene_name)[:60] or "scene"
    return root / f"{stamp}-{safe}"
