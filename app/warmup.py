"""Start-up warm-up: JIT-compile every numba kernel before any loop runs, so no compilation lands in a control cycle."""

from __future__ import annotations

import functools
import importlib

#: The modules whose numba kernels the loops run, each with a ``warmup()`` that compiles the signatures they use
#: (core.window_search's also compiles the rg binning kernel of core.histogram). The test suite compiles them in
#: parallel, one process each, before its workers start (tests/conftest.py).
KERNEL_MODULES = ("core.harmonic", "core.visibility", "core.window_search", "drivers.sim.panoramic")


@functools.cache
def warmup() -> None:
    for name in KERNEL_MODULES:
        importlib.import_module(name).warmup()
