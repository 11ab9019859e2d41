"""Logging for the ``viewpoint`` command: one handler and one line format for the ``viewpoint`` logger, on stderr.

Modules log through ``logging.getLogger("viewpoint")`` (or a child such as ``viewpoint.runtime``); only the CLI
calls :func:`configure`, so a program that imports the package keeps its own logging setup. Every record is one
line ``viewpoint: LEVEL: message`` (level in lower case), the same shape as the CLI's user-error line, with control
characters escaped so a hostile file name cannot forge a second line.
"""

from __future__ import annotations

import logging
import sys

from core.toml_fields import one_line

LOGGER_NAME = "viewpoint"

#: ``-v`` / ``-q`` counts (verbose minus quiet) to levels: the default shows warnings and errors, ``-v`` adds info,
#: ``-vv`` debug; ``-q`` leaves errors only, ``-qq`` critical only.
_LEVELS = {-2: logging.CRITICAL, -1: logging.ERROR, 0: logging.WARNING, 1: logging.INFO, 2: logging.DEBUG}


class _LineFormatter(logging.Formatter):
    """``NAME: level: message`` on one line; an exception's traceback is left out (a user reads one line)."""

    def format(self, record: logging.LogRecord) -> str:
        return one_line(f"{record.name}: {record.levelname.lower()}: {record.getMessage()}")


class _StderrHandler(logging.Handler):
    """Writes to whatever ``sys.stderr`` is when a record arrives, not when the handler was made: tests and
    embedding tools swap the stream, and a handler holding the old one would write into a closed file."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            sys.stderr.write(self.format(record) + "\n")
            sys.stderr.flush()
        except Exception:  # logging must never take the program down: the stdlib's own policy
            self.handleError(record)


_HANDLER = _StderrHandler()
_HANDLER.setFormatter(_LineFormatter())


def level_for(verbosity: int) -> int:
    """The logging level for ``verbosity`` = number of ``-v`` minus number of ``-q`` (clamped to -2..2)."""
    return _LEVELS[max(-2, min(2, verbosity))]


def configure(verbosity: int = 0) -> logging.Logger:
    """Give the ``viewpoint`` logger its one stderr handler (once, however often this is called) and the level
    for ``verbosity`` (see :func:`level_for`); returns the logger."""
    logger = logging.getLogger(LOGGER_NAME)
    if _HANDLER not in logger.handlers:
        logger.addHandler(_HANDLER)
    logger.setLevel(level_for(verbosity))
    return logger
