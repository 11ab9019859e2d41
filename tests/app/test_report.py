"""``viewpoint report``: the series, the plots and the printed metrics of a run, and which paths are runs.

Shows: a simulated run gives the trajectory, timeline and error plots as valid PNGs of a sane size; the printed
metrics read back equal to the run's metrics; a hardware run (no ground truth) writes no error plot and says so;
snapshots without estimates, with NaN or infinite values still plot; a run without cycles, a missing path and a
folder without runs are one-line errors.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from app.headless import run_headless
from app.report import RUN_FILE, RunData, find_runs, print_report, report_run
from app.report.series import STATES, series_from_snapshots
from core.errors import ViewpointError
from core.messages import TargetEstimate, TargetState
from core.scene import load_scene

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run():
    scene = load_scene("paper_room")
    snaps = []
    metrics = run_headless(scene, duration=12.0, seed=1, progress=False, observations="simulated",
                           on_cycle=lambda p, w: snaps.append(p.snapshot))
    return RunData("20260101T000000Z-paper_room", scene, json.loads(json.dumps(metrics)), tuple(snaps))


def _check_png(path) -> np.ndarray:
    assert path.read_bytes()[:8] == PNG_MAGIC
    image = cv2.imread(str(path))
    assert image is not None
    h, w = image.shape[:2]
    assert 500 <= w <= 2500 and 300 <= h <= 2500, (path.name, w, h)
    assert float(image.std()) > 10.0, f"{path.name} is nearly blank"
    return image


def test_a_simulated_run_writes_the_three_plots(run, tmp_path):
    report = report_run(run, tmp_path / "out")
    assert [p.name for p in report.plots] == ["trajectory.png", "timeline.png", "errors.png"]
    for plot in report.plots:
        assert plot.parent == tmp_path / "out"
        _check_png(plot)
    assert report.notes == ()


def test_the_printed_metrics_read_back_equal_to_the_runs(run, tmp_path):
    out = io.StringIO()
    print_report(report_run(run, tmp_path), out)
    lines = out.getvalue().splitlines()
    assert lines[0] == f"run {run.name}"
    printed = {}
    for line in lines[1:]:
        key, _, value = line.strip().partition("  ")
        if key in run.metrics:
            printed[key] = json.loads(value)
    assert printed == run.metrics
    assert sum(line.strip().startswith("plot ") for line in lines) == 3
    as_json = io.StringIO()
    print_report(report_run(run, tmp_path), as_json, as_json=True)
    obj = json.loads(as_json.getvalue())
    assert obj["metrics"] == run.metrics and len(obj["plots"]) == 3


def test_a_hardware_run_has_no_error_plot_and_says_no_ground_truth(run, tmp_path):
    hardware = replace(run, snapshots=tuple(replace(s, truth_subject=None, true_speed=None) for s in run.snapshots),
                       metrics=None)
    report = report_run(hardware, tmp_path)
    assert [p.name for p in report.plots] == ["trajectory.png", "timeline.png"]
    assert any("no ground truth" in n for n in report.notes)
    out = io.StringIO()
    print_report(report, out)
    assert "no ground truth" in out.getvalue() and "no metrics" in out.getvalue()
    for plot in report.plots:
        _check_png(plot)


def test_series_follow_the_snapshots(run):
    s = series_from_snapshots(run.snapshots, run.scene.camera.position)
    assert len(s) == len(run.snapshots) and s.has_truth
    assert np.all(np.diff(s.t) > 0)
    first = run.snapshots[0]
    assert tuple(s.robot[0]) == (first.pose.x, first.pose.y, first.pose.yaw)
    ok = s.estimate_ok
    assert ok.any() and np.isfinite(s.triangulation_error[ok]).all() and np.isnan(s.triangulation_error[~ok]).all()
    assert set(np.unique(s.state)) <= set(range(-1, len(STATES)))
    # Errors against the truth are small in this easy run: centimetres and a fraction of a degree at the median.
    assert np.nanmedian(s.triangulation_error) < 0.1
    assert np.degrees(np.nanmedian(s.heading_error_stationary)) < 2.0


def test_hostile_values_in_snapshots_still_plot(run, tmp_path):
    bad = []
    for i, snap in enumerate(run.snapshots):
        if i % 3 == 0:
            est = TargetEstimate(position=None, stamp=snap.stamp)  # no estimate at all
        elif i % 3 == 1:
            est = TargetEstimate(position=(math.nan, math.inf), stamp=snap.stamp, state=TargetState.OK,
                                 kappa=math.inf)
        else:
            est = TargetEstimate(position=(1.0, 1.0), stamp=snap.stamp, state=TargetState.SUSPECT, kappa=-1.0)
        bad.append(replace(snap, estimate=est, plan=None, decision=None))
    report = report_run(replace(run, snapshots=tuple(bad)), tmp_path)
    assert len(report.plots) == 3
    for plot in report.plots:
        assert plot.read_bytes()[:8] == PNG_MAGIC


def test_a_run_without_cycles_is_a_one_line_error(run, tmp_path):
    with pytest.raises(ViewpointError, match="no control cycle") as info:
        report_run(replace(run, snapshots=()), tmp_path)
    assert "\n" not in str(info.value)


def test_which_paths_are_runs(tmp_path):
    with pytest.raises(ViewpointError, match="no such file"):
        find_runs(tmp_path / "missing")
    with pytest.raises(ViewpointError, match="no recorded run"):
        find_runs(tmp_path)
    for name in ("b-run", "a-run"):
        (tmp_path / name).mkdir()
        (tmp_path / name / RUN_FILE).write_bytes(b"")
    (tmp_path / "not-a-run").mkdir()
    assert find_runs(tmp_path) == [tmp_path / "a-run", tmp_path / "b-run"]
    assert find_runs(tmp_path / "a-run") == [tmp_path / "a-run"]
    assert find_runs(tmp_path / "a-run" / RUN_FILE) == [tmp_path / "a-run" / RUN_FILE]
