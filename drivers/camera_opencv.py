"""A camera driver for real framegrabbers through ``cv2.VideoCapture``: device index, /dev/videoN, file or RTSP URL.

Frames are grabbed on the driver's own thread; readers take the latest :class:`core.frames.Frame` (a reference
swap, so readers never wait for the grabber). A source that stops delivering (end of file, unplugged device, dropped
stream) is reported through :meth:`OpenCVCamera.status` and reopened with exponential back-off; a frame older than
``stale_after`` also reports the camera as down.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2

from core.errors import LinkError
from core.frames import Frame


@dataclass(frozen=True, slots=True)
class CameraStatus:
    """What a camera reports: ``ok`` is False while it delivers no fresh frames; ``message`` is one line.

    ``frames`` counts frames delivered since start, ``reopens`` successful reopenings of the source.
    """

    ok: bool
    message: str
    frames: int = 0
    reopens: int = 0


class OpenCVCamera:
    """Grab frames from ``source`` on a background thread and hand out the latest one.

    ``source``: an int (or a string of digits) is a device index; any other string is passed to OpenCV as is
    (``/dev/video2``, ``recording.avi``, ``rtsp://…``). ``name`` is the camera name put in frames and messages.
    ``stale_after`` (s): no frame for this long means the camera is down. ``backoff`` (s): first and longest wait
    between reopen attempts. ``timeout`` (s): OpenCV's open and read timeouts, where the backend honours them.
    A video file is paced at its own frame rate, like a live camera. ``clock`` gives frame stamps (s).

    Raises :class:`core.errors.LinkError` when the source cannot be opened at all.
    """

    def __init__(
        self,
        source: int | str,
        *,
        name: str = "camera",
        stale_after: float = 1.0,
        backoff: tuple[float, float] = (0.5, 8.0),
        timeout: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._source: int | str = int(source) if isinstance(source, str) and source.isdigit() else source
        self._name = name
        self._stale_after = stale_after
        self._backoff = backoff
        self._timeout_ms = int(timeout * 1000)
        self._clock = clock
        self._is_file = isinstance(self._source, str) and Path(self._source).is_file()
        capture = self._open()
        if capture is None:
            raise LinkError(f"camera {name!r}: cannot open source {self._source!r} (missing, busy or unsupported)")
        self._lock = threading.Lock()
        self._latest: Frame | None = None
        self._status = CameraStatus(True, f"camera {name!r}: opened {self._source!r}")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(capture,), name=f"camera-{name}", daemon=True)
        self._thread.start()

    def latest(self) -> Frame | None:
        """The most recent frame, or None before the first one."""
        return self._latest

    def status(self) -> CameraStatus:
        """The grabber's state; a healthy grabber whose last frame is older than ``stale_after`` is reported down."""
        with self._lock:
            status, latest = self._status, self._latest
        if status.ok and latest is not None:
            age = self._clock() - latest.stamp
            if age > self._stale_after:
                message = f"camera {self._name!r}: no frame for {age:.1f} s"
                return CameraStatus(False, message, status.frames, status.reopens)
        return status

    def close(self) -> None:
        """Stop the grabber thread and release the source."""
        self._stop.set()
        self._thread.join(timeout=self._timeout_ms / 1000 + 1.0)

    def __enter__(self) -> OpenCVCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _open(self) -> cv2.VideoCapture | None:
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, self._timeout_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, self._timeout_ms]
        capture = cv2.VideoCapture(self._source, cv2.CAP_ANY, params)
        if capture.isOpened():
            return capture
        capture.release()
        return None

    def _period(self, capture: cv2.VideoCapture) -> float:
        """The pause (s) between reads: a file's frame period (else it plays as fast as it decodes), else 0."""
        return 1.0 / (capture.get(cv2.CAP_PROP_FPS) or 30.0) if self._is_file else 0.0

    def _set_status(self, ok: bool, message: str, *, frame: bool = False, reopened: bool = False) -> None:
        with self._lock:
            old = self._status
            self._status = CameraStatus(
                ok, f"camera {self._name!r}: {message}", old.frames + int(frame), old.reopens + int(reopened)
            )

    def _run(self, opened: cv2.VideoCapture) -> None:
        capture: cv2.VideoCapture | None = opened  # None while the source is gone and being reopened
        seq = 0
        delay = self._backoff[0]
        attempts = 0
        period = self._period(opened)
        try:
            while not self._stop.is_set():
                if capture is None:
                    capture = self._open()
                    if capture is None:
                        attempts += 1
                        message = f"cannot reopen {self._source!r} (attempt {attempts}), retry in {delay:.1f} s"
                        self._set_status(False, message)
                        self._stop.wait(delay)
                        delay = min(2.0 * delay, self._backoff[1])
                        continue
                    self._set_status(True, f"reopened {self._source!r}", reopened=True)
                    delay, attempts = self._backoff[0], 0
                    period = self._period(capture)
                started = self._clock()
                ok, bgr = capture.read()
                if not ok or bgr is None:
                    capture.release()
                    capture = None
                    self._set_status(False, f"{self._source!r} stopped delivering (end of stream or device gone)")
                    self._stop.wait(delay)  # give a vanished device time to come back before hammering it
                    continue
                frame = Frame(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), self._clock(), self._name, seq)
                seq += 1
                with self._lock:
                    self._latest = frame
                self._set_status(True, f"streaming {self._source!r}", frame=True)
                if period:
                    self._stop.wait(max(0.0, period - (self._clock() - started)))
        finally:
            if capture is not None:
                capture.release()
