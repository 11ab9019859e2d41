"""One robot, one port: an exclusive lock on a serial port for as long as a driver uses it, naming the holder.

The lock is ``fcntl.flock`` on a lock file named after the port (in the system's temporary folder), which records
the holder's pid so a refusal can say who holds it. flock locks belong to an open file description, so a second
driver in the same process is refused like another process, and the kernel drops the lock when its holder dies:
the file of a killed holder is harmless. A holder that releases removes the file while it still holds the lock,
and a taker checks that the file it locked is still the one at the path, so two can never hold it at once. The
driver also opens the device itself with pyserial's ``exclusive=True``, which
catches a second path to the same device and other programs that lock the device.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import re
import tempfile
from pathlib import Path

from core.errors import LinkError

#: How often a taker retries when the file it locked was removed or replaced in between (a holder releasing).
_ATTEMPTS = 5


def lock_path(port: str, folder: str | os.PathLike[str] | None = None) -> Path:
    """The lock file of serial ``port``: readable after the port's absolute path, with a short hash that keeps two
    paths from sharing a name (``/dev/tty_S1`` and ``/dev/tty/S1``)."""
    absolute = os.path.abspath(port)
    readable = re.sub(r"[^A-Za-z0-9.-]", "_", absolute.strip("/"))[-64:]
    digest = hashlib.sha256(absolute.encode("utf-8", "surrogateescape")).hexdigest()[:8]
    return Path(folder or tempfile.gettempdir()) / f"viewpoint-port-{readable}-{digest}.lock"


class PortLock:
    """An exclusive lock on serial ``port``, taken at construction and held until :meth:`release`.

    Raises :class:`LinkError` (one line) if another holder has it: "... is in use by another process (pid N)",
    or "... by this process" for a second driver here.
    """

    def __init__(self, port: str, folder: str | os.PathLike[str] | None = None) -> None:
        self.port = port
        self.path = lock_path(port, folder)
        fd, problem = self._take()
        if problem is not None:
            # Raised here, outside any handler, so no OS error hangs behind it: callers that report the OS error
            # behind a LinkError (check-rig) would show EAGAIN instead of the holder.
            raise LinkError(problem)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd: int | None = fd

    def _take(self) -> tuple[int, str | None]:
        """Open the lock file and flock it: (fd, None), or (-1, why not) with nothing left open."""
        for _ in range(_ATTEMPTS):
            fd, problem = self._take_once()
            if problem is not None or self._is_current(fd):
                return fd, problem
            os.close(fd)  # we locked a file its holder removed on release: lock the one at the path now
        return -1, f"cannot lock rFLEX port {self.port}: lock file {self.path} keeps being replaced"

    def _take_once(self) -> tuple[int, str | None]:
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except (OSError, ValueError) as exc:  # ValueError: a NUL in the folder
            reason = getattr(exc, "strerror", None) or exc
            return -1, f"cannot lock rFLEX port {self.port}: lock file {self.path}: {reason}"
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_pid(fd)
            os.close(fd)
            return -1, f"rFLEX port {self.port} is in use by {_describe(holder)}"
        except OSError as exc:
            os.close(fd)
            return -1, f"cannot lock rFLEX port {self.port}: lock file {self.path}: {exc.strerror or exc}"
        return fd, None

    def _is_current(self, fd: int) -> bool:
        """Whether ``fd`` is still the file at :attr:`path` (not one a releasing holder has removed)."""
        try:
            at_path = os.stat(self.path)
        except FileNotFoundError:
            return False
        mine = os.fstat(fd)
        return (at_path.st_dev, at_path.st_ino) == (mine.st_dev, mine.st_ino)

    def release(self) -> None:
        """Give the port up and remove the lock file (idempotent); removed while still locked, see the module."""
        if self._fd is not None:
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass  # removed by hand; the lock is ours until the close below either way
            os.close(self._fd)
            self._fd = None


def _read_pid(fd: int) -> int | None:
    """The pid the holder wrote into the lock file, None if it is not (yet) readable as one."""
    text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    return int(text) if text.isdigit() else None


def _describe(pid: int | None) -> str:
    if pid is None:
        return "another process"
    if pid == os.getpid():
        return f"another driver in this process (pid {pid})"
    return f"another process (pid {pid})"
