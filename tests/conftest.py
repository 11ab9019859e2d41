"""Shared test set-up: makes ``tests/support.py`` importable as ``support`` (tests run in importlib mode)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def pytest_configure(config) -> None:
    config.addinivalue_line(
        "markers", "wallclock: an end-to-end timing test on the wall clock (real threads, real time, timing slack)"
    )
