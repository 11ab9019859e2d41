"""``viewpoint replay`` from the command line: it serves a recording and stops on Ctrl-C; bad files are one line."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

from app.headless import run_headless
from app.recording.run import RecordSpec
from core.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]


def _start(*args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "app.cli", "replay", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)


def test_replay_serves_a_recording_and_stops_on_ctrl_c(tmp_path) -> None:
    run = tmp_path / "run"
    run_headless(load_scene("paper_room"), duration=3.0, progress=False, observations="simulated",
                 record=RecordSpec(path=run))
    proc = _start(str(run), "--port", "0", "--speed", "2", "--play")
    try:
        for _ in range(20):  # viser's banner comes first; each read blocks until a line (or the process ends)
            line = proc.stdout.readline()
            if line.startswith("viewpoint replay: ") or not line:
                break
        assert line.startswith("viewpoint replay: http://127.0.0.1:"), (line, proc.stderr.read() if proc.poll() else "")
        url = line.split()[2]
        with urllib.request.urlopen(url + "/", timeout=10) as page:
            assert page.status == 200
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err


@pytest.mark.parametrize(("args", "words"), [
    (("missing",), "no recording there"),
    (("{run}", "--speed", "9"), "must be a finite number in [0.25, 8]"),
    (("{run}", "--speed", "nan"), "must be a finite number in [0.25, 8]"),
])
def test_bad_files_and_flags_are_one_line_and_exit_2(tmp_path, args, words) -> None:
    (tmp_path / "run").mkdir()
    proc = _start(*(a.format(run=tmp_path / "run") for a in args))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and len(err.strip().splitlines()) == 1 and words in err, err
