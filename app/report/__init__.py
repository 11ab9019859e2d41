"""``viewpoint report FILE|DIR``: a recorded run's metrics on stdout and its plots as PNG files.

A run is what ``app.recording`` writes (``runs/<UTC>-<scene>/`` with ``run.mcap``, ``metrics.json``, the event log
and the scene); the report reads it only through ``app.recording.reader``. DIR may be one run or a folder of runs
(each reported, in name order). The plots go to ``<run>/report/`` unless ``--out`` says otherwise:

* ``trajectory.png``: the robot's path over the final κ field, with the obstacles, the stationary camera, the OK
  estimates and, in simulation, the person's true path;
* ``timeline.png``: κ, V, speed and the target state over time;
* ``errors.png`` (simulation only; a hardware run prints "no ground truth"): the heading error of the estimate from
  each camera and the triangulation error over time.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from app.pipeline import Snapshot
from app.report.plots import errors_plot, timeline_plot, trajectory_plot
from app.report.series import series_from_snapshots
from core.errors import ViewpointError
from core.scene import Scene, parse_scene

#: The file a run directory is recognised by.
RUN_FILE = "run.mcap"


@dataclass(frozen=True, slots=True)
class RunData:
    """One run as the report needs it: its name, scene, metrics (None if the run wrote none) and its snapshots in
    time order."""

    name: str
    scene: Scene
    metrics: dict | None
    snapshots: Sequence[Snapshot]


@dataclass(frozen=True, slots=True)
class RunReport:
    """What the report of one run wrote: the plots' paths, and notes for the reader (e.g. "no ground truth")."""

    name: str
    metrics: dict | None
    plots: tuple[Path, ...]
    notes: tuple[str, ...]


def find_runs(path: Path) -> list[Path]:
    """The runs to report for ``path``: a ``run.mcap`` file or any file given, one run directory, or every run
    directory directly inside a folder (name order). A one-line ViewpointError when there is none."""
    if not path.exists():
        raise ViewpointError(f"{path}: no such file or directory")
    if path.is_file() or (path / RUN_FILE).is_file():
        return [path]
    if not path.is_dir():
        raise ViewpointError(f"{path}: not a file or a directory")
    runs = sorted(p for p in path.iterdir() if p.is_dir() and (p / RUN_FILE).is_file())
    if not runs:
        raise ViewpointError(f"{path}: no recorded run in it (a run directory holds {RUN_FILE})")
    return runs


def load_run(path: Path) -> RunData:
    """Read one run with ``app.recording.reader`` (its errors are one-line ViewpointErrors)."""
    from app.recording.reader import open_recording, snapshots

    rec = open_recording(path)
    scene = parse_scene(rec.scene_text, source=rec.path)
    run_dir = rec.path.parent if rec.path.is_file() else rec.path
    return RunData(run_dir.name, scene, rec.metrics, tuple(snapshots(rec)))


def report_run(run: RunData, out_dir: Path) -> RunReport:
    """Write the plots of ``run`` into ``out_dir`` (created if needed) and say what was written."""
    if not run.snapshots:
        raise ViewpointError(f"{run.name}: the recording holds no control cycle")
    series = series_from_snapshots(run.snapshots, run.scene.camera.position)
    plots = [trajectory_plot(series, run.scene, out_dir / "trajectory.png"),
             timeline_plot(series, run.scene, out_dir / "timeline.png")]
    notes: list[str] = []
    if series.has_truth:
        plots.append(errors_plot(series, run.scene, out_dir / "errors.png"))
    else:
        notes.append("no ground truth (a hardware recording): no heading or triangulation error plot")
    return RunReport(run.name, run.metrics, tuple(plots), tuple(notes))


def print_report(report: RunReport, stream: TextIO, as_json: bool = False) -> None:
    """The metrics (``key  value`` lines, each value as JSON, so that they read back exactly) and the plots; with
    ``as_json`` one JSON object per run instead."""
    if as_json:
        stream.write(json.dumps({"run": report.name, "metrics": report.metrics,
                                 "plots": [str(p) for p in report.plots], "notes": list(report.notes)}) + "\n")
        return
    stream.write(f"run {report.name}\n")
    if report.metrics is None:
        stream.write("  no metrics (the run wrote no metrics.json)\n")
    else:
        width = max((len(k) for k in report.metrics), default=0)
        for key, value in report.metrics.items():
            stream.write(f"  {key:<{width}}  {json.dumps(value)}\n")
    for note in report.notes:
        stream.write(f"  {note}\n")
    for plot in report.plots:
        stream.write(f"  plot {plot}\n")


def report_paths(paths: Iterable[Path], out: Path | None, stream: TextIO, as_json: bool = False) -> int:
    """Report every run under ``paths`` (see ``find_runs``): each run's plots to ``out/<run>/`` when ``out`` is
    given, else to ``<run>/report/``. Returns the number of runs reported."""
    count = 0
    for given in paths:
        runs = find_runs(given)
        for run_path in runs:
            run = load_run(run_path)
            run_dir = run_path.parent if run_path.is_file() else run_path
            target = run_dir / "report" if out is None else (out / run.name if len(runs) > 1 else out)
            print_report(report_run(run, target), stream, as_json)
            count += 1
    return count
