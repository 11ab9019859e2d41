"""``viewpoint report`` on recorded runs, through the command line.

Shows: on a recorded headless run the report prints metrics equal to its ``metrics.json`` and writes the plots
into the run's ``report/``; a folder of runs reports each; bad inputs (a missing path, an empty folder, a garbage
file, a file cut short before its first cycle, a file from a newer format) exit 2 with one line on stderr (these
through ``app.cli.main`` in the test's process).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.writer import Writer

from app.cli import main
from app.headless import run_headless
from app.recording.messages import FORMAT_VERSION
from app.recording.run import MCAP_NAME, METRICS_NAME, RecordSpec
from core.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A recorded 10 s headless run of the paper room (simulated bearings)."""
    directory = tmp_path_factory.mktemp("runs") / "20260101T000000Z-paper_room"
    run_headless(load_scene("paper_room"), duration=10.0, seed=2, progress=False, observations="simulated",
                 record=RecordSpec(path=directory))
    return directory


def _viewpoint(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300,
                          env=env, cwd=ROOT, check=False)


def _printed_metrics(stdout: str) -> dict:
    out = {}
    for line in stdout.splitlines():
        if line.startswith("  ") and not line.strip().startswith(("plot ", "no ")):
            key, _, value = line.strip().partition("  ")
            out[key] = json.loads(value)
    return out


def test_report_prints_the_metrics_of_metrics_json_and_writes_the_plots(run_dir) -> None:
    done = _viewpoint("report", str(run_dir))
    assert done.returncode == 0, done.stderr
    assert _printed_metrics(done.stdout) == json.loads((run_dir / METRICS_NAME).read_text())
    for name in ("trajectory.png", "timeline.png", "errors.png"):
        path = run_dir / "report" / name
        assert path.read_bytes()[:4] == b"\x89PNG" and path.stat().st_size > 20_000, name
        assert f"plot {path}" in done.stdout


def test_a_folder_of_runs_reports_each_into_its_own_folder(run_dir, tmp_path) -> None:
    for name in ("b-run", "a-run"):
        shutil.copytree(run_dir, tmp_path / "runs" / name)
    done = _viewpoint("report", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--json")
    assert done.returncode == 0, done.stderr
    reports = [json.loads(line) for line in done.stdout.splitlines()]
    assert [r["run"] for r in reports] == ["a-run", "b-run"]
    for r in reports:
        assert r["metrics"] == json.loads((run_dir / METRICS_NAME).read_text())
        assert {Path(p).parent for p in r["plots"]} == {tmp_path / "out" / r["run"]}


def _newer(path: Path) -> Path:
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("viewpoint", {"format_version": str(FORMAT_VERSION + 1)})
        w.finish()
    return path


def _cut(run_dir: Path, to: Path, size: int) -> Path:
    to.write_bytes((run_dir / MCAP_NAME).read_bytes()[:size])
    return to


@pytest.mark.parametrize(("make", "words"), [
    (lambda run, tmp: tmp / "missing", "no such file or directory"),
    (lambda run, tmp: tmp, "no recorded run in it"),
    (lambda run, tmp: (tmp / "junk.mcap").write_bytes(b"\x00garbage" * 50) and tmp / "junk.mcap", "not a"),
    (lambda run, tmp: _cut(run, tmp / "cut.mcap", 200), "recording"),
    (lambda run, tmp: _newer(tmp / "newer.mcap"), f"recorded in format {FORMAT_VERSION + 1}, newer"),
])
def test_bad_inputs_are_one_line_and_exit_2(run_dir, tmp_path, make, words, capsys) -> None:
    # In-process (the two tests above run the real command): a fresh interpreter per case cost 1.6 s of CPU each.
    status = main(["report", str(make(run_dir, tmp_path))])
    out, err = capsys.readouterr()
    assert status == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in err, err
