"""``viewpoint bench``: the runner finds the benchmark modules, runs them all quickly, and refuses unknown names."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from app.bench import available, run_benchmarks
from core.errors import ViewpointError


def test_every_benchmark_module_is_listed():
    assert {"harmonic", "vision", "pipeline", "rflex", "console"} <= set(available())


@pytest.fixture(scope="module")
def quick_json() -> subprocess.CompletedProcess[str]:
    """``viewpoint bench --quick --json`` in a fresh interpreter: every benchmark once (about 20 s of CPU), shared by
    the tests of its output."""
    return subprocess.run(
        [sys.executable, "-m", "app.cli", "bench", "--quick", "--json"], capture_output=True, text=True, timeout=300
    )


def test_quick_json_stdout_is_pure_json(quick_json):
    """Every benchmark, the console's viser server included, keeps stdout for the one JSON list."""
    assert quick_json.returncode == 0, quick_json.stderr[-2000:]
    rows = json.loads(quick_json.stdout)
    assert {r["benchmark"] for r in rows} == set(available())
    assert all({"benchmark", "name", "value", "unit"} <= set(r) for r in rows)
    assert "viser" in quick_json.stderr  # the banner still reaches the user, on stderr


def test_quick_pipeline_benchmark_reports_figures(quick_json):
    rows = [r for r in json.loads(quick_json.stdout) if r["benchmark"] == "pipeline"]
    assert rows and all(r["value"] > 0 for r in rows)
    assert "plan warm p95 paper_room" in quick_json.stderr
    # Every warm plan figure comes with its ratio to the cold anchor measured in the same run.
    warm = [r for r in rows if r["name"].startswith("plan warm")]
    assert warm and all(r["ratio_vs_cold"] > 0 for r in warm)


def test_unknown_benchmark_is_one_line_error():
    with pytest.raises(ViewpointError, match="unknown benchmark 'nope'"):
        run_benchmarks(["nope"])
