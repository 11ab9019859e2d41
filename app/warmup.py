"""Start-up warm-up: JIT-compile every numba kernel before any loop runs, so no compilation lands in a control cycle."""

from __future__ import annotations

import functools


@functools.cache
def warmup() -> None:
    from core import harmonic, visibility, window_search
    from drivers.sim import panoramic

    harmonic.warmup()
    visibility.warmup()
    window_search.warmup()  # also compiles the rg binning kernel
    panoramic.warmup()
