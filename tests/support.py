"""Helpers shared by test modules (import as ``from support import ...``)."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
import textwrap
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from core.grid import GridSpec

#: Debian's Chromium, driven by Playwright in the browser tests, and the flags it needs in a container without a GPU
#: (viser_notes.md: software WebGL through SwiftShader). Screenshots go to ``test-output/``.
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
]
SCREENSHOTS = Path(__file__).resolve().parents[1] / "test-output"


def chromium_context(playwright: Any, profile_dir: Path) -> Any:
    """A headless Chromium (``CHROMIUM`` with ``CHROMIUM_ARGS``) on a fresh profile in ``profile_dir``, its pages
    1600 x 1000 px: the browser every browser test drives (``playwright`` a started ``sync_playwright()``)."""
    return playwright.chromium.launch_persistent_context(
        str(profile_dir), executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
        viewport={"width": 1600, "height": 1000},
    )


def console_browser_module() -> types.ModuleType:
    """``tests/browser/test_console_browser.py`` loaded as a module of its own, for another browser test module to take
    its fixtures and helpers from (``browser``, ``_serve``, ``_open``...). When Playwright or Chromium is missing,
    loading it raises pytest's module-level skip, which skips the importing module too."""
    spec = importlib.util.spec_from_file_location(
        "_console_browser", Path(__file__).resolve().parent / "browser" / "test_console_browser.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def control_cycles(duration_s: float, control_rate_hz: float) -> int:
    """The control cycles of a headless run of ``duration_s`` (s): one at t = 0 and one every 1/rate s up to the
    end, inclusive (the runner steps at the physics rate and allows 1e-9 s of rounding)."""
    return math.floor(duration_s * control_rate_hz + 1e-9) + 1


def wait_for(predicate: Callable[[], object], timeout: float = 5.0, step: float = 0.02) -> bool:
    """Poll ``predicate`` every ``step`` s until it is truthy or ``timeout`` s pass; return its last truth value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())


#: Run in a fresh interpreter: exec the warm-up (argv[1]), note every compiled signature of core's and drivers' numba
#: kernels, exec the workload (argv[2]), and print as JSON how many the warm-up compiled and what the workload added.
_SIGNATURES = """
import json, sys
from numba.core.registry import CPUDispatcher

def signatures():
    return {f"{m.__name__}.{n}": {str(s) for s in k.signatures} for m in list(sys.modules.values())
            if getattr(m, "__name__", "").startswith(("core.", "drivers.")) for n, k in vars(m).items()
            if isinstance(k, CPUDispatcher) and k.__module__ == m.__name__}

exec(sys.argv[1])
warm = signatures()
exec(sys.argv[2])
new = {name: sorted(sigs - warm.get(name, set())) for name, sigs in signatures().items()}
print(json.dumps({"warm": sum(map(len, warm.values())), "new": {n: s for n, s in new.items() if s}}))
"""


def signatures_beyond_warmup(warmup: str, workload: str) -> tuple[int, dict[str, list[str]]]:
    """Run the statements ``warmup`` and then ``workload`` in a fresh interpreter (so no other test has compiled
    anything): (how many numba signatures of core's and drivers' kernels the warm-up compiled, and the ones the
    workload compiled on top, by ``module.kernel``). A warm-up that covers its modules leaves the second part empty."""
    argv = [sys.executable, "-c", _SIGNATURES, textwrap.dedent(warmup), textwrap.dedent(workload)]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=600, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.splitlines()[-1])
    return int(result["warm"]), dict(result["new"])


def grazes_a_corner(g: GridSpec, a: np.ndarray, b: np.ndarray, tol: float = 1e-3) -> bool:
    """Whether the segment a -> b (world m) passes within ``tol`` grid units of a cell corner (exact distance to every
    corner; sampling the segment missed a pass at 3e-4 cells, seed 4314)."""
    ua, ub = g.to_grid_units(a), g.to_grid_units(b)
    corners = np.stack(np.meshgrid(np.arange(g.nx + 1), np.arange(g.ny + 1)), axis=-1).reshape(-1, 2).astype(float)
    d = ub - ua
    t = np.clip(((corners - ua) @ d) / float(d @ d), 0.0, 1.0)
    nearest = ua + t[:, None] * d
    return bool((np.abs(nearest - corners).max(axis=1) < tol).any())
