"""``viewpoint bench``: the runner finds the benchmark modules, runs one quickly, and refuses unknown names."""

from __future__ import annotations

import pytest

from app.bench import available, run_benchmarks
from core.errors import ViewpointError


def test_every_benchmark_module_is_listed():
    assert {"harmonic", "vision", "pipeline", "rflex", "console"} <= set(available())


def test_quick_pipeline_benchmark_reports_figures(capsys):
    rows = run_benchmarks(["pipeline"], quick=True)
    assert rows and all({"benchmark", "name", "value", "unit"} <= set(r) for r in rows)
    assert all(r["value"] > 0 for r in rows)
    assert "plan warm paper_room" in capsys.readouterr().err


def test_unknown_benchmark_is_one_line_error():
    with pytest.raises(ViewpointError, match="unknown benchmark 'nope'"):
        run_benchmarks(["nope"])
