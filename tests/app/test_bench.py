"""``viewpoint bench``: the runner finds the benchmark modules, runs one quickly, and refuses unknown names."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from app.bench import available, run_benchmarks
from core.errors import ViewpointError


def test_every_benchmark_module_is_listed():
    assert {"harmonic", "vision", "pipeline", "rflex", "console"} <= set(available())


def test_quick_pipeline_benchmark_reports_figures(capsys):
    rows = run_benchmarks(["pipeline"], quick=True)
    assert rows and all({"benchmark", "name", "value", "unit"} <= set(r) for r in rows)
    assert all(r["value"] > 0 for r in rows)
    assert "plan warm p95 paper_room" in capsys.readouterr().err
    # Every warm plan figure comes with its ratio to the cold anchor measured in the same run.
    warm = [r for r in rows if r["name"].startswith("plan warm")]
    assert warm and all(r["ratio_vs_cold"] > 0 for r in warm)


def test_unknown_benchmark_is_one_line_error():
    with pytest.raises(ViewpointError, match="unknown benchmark 'nope'"):
        run_benchmarks(["nope"])


def test_quick_json_stdout_is_pure_json():
    """Every benchmark, the console's viser server included, keeps stdout for the one JSON list."""
    res = subprocess.run(
        [sys.executable, "-m", "app.cli", "bench", "--quick", "--json"], capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr[-2000:]
    rows = json.loads(res.stdout)
    assert {r["benchmark"] for r in rows} >= {"harmonic", "vision", "pipeline", "rflex", "console"}
    assert "viser" in res.stderr  # the banner still reaches the user, on stderr
