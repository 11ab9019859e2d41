"""``viewpoint bench``: run the benchmark modules in ``app.benchmarks`` and print their figures as a table.

The table goes to stderr. stdout is kept for the caller's JSON (``viewpoint bench --json``): while a benchmark runs,
anything it prints on stdout (viser's start-up banner, for one) is sent to stderr instead.
"""

from __future__ import annotations

import contextlib
import importlib
import pkgutil
import sys

import app.benchmarks as benchmarks
from core.errors import ViewpointError

#: The keys every benchmark row has, printed as columns; any others are printed as ``key=value`` after them.
_COLUMNS = {"benchmark", "name", "value", "unit"}


def available() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__))


def _format(value: object) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def run_benchmarks(only: list[str] | None = None, quick: bool = False) -> list[dict]:
    """Run the named benchmark modules (all by default); print a table to stderr as results arrive; return them."""
    names = available()
    unknown = sorted(set(only or ()) - set(names))
    if unknown:
        raise ViewpointError(f"bench: unknown benchmark {unknown[0]!r} (available: {', '.join(names)})")
    results: list[dict] = []
    for name in only or names:
        module = importlib.import_module(f"app.benchmarks.{name}")
        print(f"== {name}{' (quick)' if quick else ''}", file=sys.stderr, flush=True)
        with contextlib.redirect_stdout(sys.stderr):
            rows = module.run(quick=quick)
        for row in rows:
            row = {"benchmark": name} | row
            results.append(row)
            extras = "  ".join(f"{k}={_format(v)}" for k, v in row.items() if k not in _COLUMNS)
            line = f"  {row['name']:<44} {_format(row['value']):>10} {row['unit']:<6} {extras}"
            print(line, file=sys.stderr, flush=True)
    return results
