"""The start-up warm-up compiles every numba signature the running stages use: no JIT lands in a control cycle."""

from __future__ import annotations

from support import signatures_beyond_warmup

#: A short vision run on a small and a large shipped scene: sensing, correspondence, planning, control, rendering.
RUNS = """
from app.headless import run_headless
from core.scene import load_scene
for name in ("paper_room", "office"):
    run_headless(load_scene(name), duration=8.0, seed=0, progress=False, observations="vision")
"""


def test_a_headless_run_after_the_warmup_compiles_nothing() -> None:
    warm, new = signatures_beyond_warmup("from app.warmup import warmup\nwarmup()", RUNS)
    assert warm > 0 and new == {}
