"""``viewpoint bench zenoh`` (app/benchmarks/zenoh.py), quick: every figure present, positive and self-consistent."""

from __future__ import annotations

import pytest

from app.bench import run_benchmarks

pytest.importorskip("zenoh")


@pytest.mark.wallclock
def test_quick_zenoh_benchmark_reports_its_figures() -> None:
    rows = {r["name"]: r for r in run_benchmarks(["zenoh"], quick=True)}
    seal, opened = rows["seal a bearing (CPU)"], rows["open a bearing (CPU)"]
    assert seal["value"] > 0 and opened["value"] > 0 and 0 < seal["hmac_share"] < 1 and 0 < opened["hmac_share"] < 1
    e2e = rows["frame -> robot command over zenoh, p50"]
    anchor = rows["anchor: raw zenoh put on loopback, p50"]
    assert e2e["frames"] == 30 and e2e["value"] <= e2e["p95_ms"] and anchor["value"] <= anchor["p95_ms"]
    # A command caused by a frame cannot reach the robot before the frame reached the pipeline and it ran.
    assert e2e["value"] > e2e["pipeline_p50_ms"] > 0
    assert e2e["ratio"] == pytest.approx(e2e["value"] / anchor["value"], rel=0.01)
