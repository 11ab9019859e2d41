"""Benchmarks behind ``viewpoint bench``.

Each module in this package exposes ``run(quick: bool = False) -> list[dict]``. Every dict has at least ``name``
(str), ``value`` (float) and ``unit`` (str); more keys (sizes, sweeps, ratios) are reported as they are. ``quick``
shrinks the problem sizes so the whole suite runs in seconds (CI smoke test); the default sizes are the ones whose
figures go in the README.
"""
