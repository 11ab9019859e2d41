"""The headless runs of issue 2's acceptance criteria, with ideal (noisy) bearing observations.

Each scene runs 120 s of simulated time; the subject stops walking well before the end, so the final pose is the
controller's converged answer for a standing subject.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from support import control_cycles

from app.headless import run_headless
from core.scene import load_scene

#: Simulated seconds of each scene's run.
DURATION_S = 120.0
TIMING_KEYS = {"mean_cycle_ms", "p95_cycle_ms", "mean_plan_ms"}
REQUIRED_KEYS = {
    "duration_s", "cycles", "collisions", "min_clearance_m", "visible_fraction", "mean_kappa",
    "final_kappa_percentile", "leaves", "mean_cycle_ms", "p95_cycle_ms",
}


@pytest.fixture(scope="module")
def runs():
    cache: dict[str, dict] = {}

    def get(name: str) -> dict:
        if name not in cache:
            cache[name] = run_headless(load_scene(name), duration=DURATION_S, seed=0, progress=False,
                                       observations="ideal")
        return cache[name]

    return get


@pytest.mark.parametrize("name", ["paper_room", "l_room", "two_rooms", "office"])
def test_scene_meets_the_criteria(runs, name):
    s = runs(name)
    assert set(s) >= REQUIRED_KEYS
    assert s["subject_stops_at_s"] < 60.0, "the subject must stand still long before the run ends"
    assert s["collisions"] == 0
    assert s["min_clearance_m"] > 0.0
    assert s["visible_fraction"] >= 0.95
    assert s["final_kappa_percentile"] <= 0.10
    assert s["distance_m"] > 1.0, "the scene must make the robot move"
    assert s["cycles"] == control_cycles(DURATION_S, load_scene(name).planner.control_rate_hz)
    assert sum(s["leaves"].values()) == s["cycles"]


def test_paper_room_forces_the_robot_to_move_to_keep_sight():
    """From its start the robot cannot see where the subject stops, so staying put would fail visibility."""
    from core.visibility import line_of_sight

    scene = load_scene("paper_room")
    assert not line_of_sight(scene.obstacle_mask(), scene.grid, scene.robot.start, scene.subject.waypoints[-1])
    assert line_of_sight(scene.obstacle_mask(), scene.grid, scene.camera.position, scene.subject.waypoints[-1])


def test_same_seed_same_run_and_seed_matters():
    """30 s runs: long enough for the person to walk, be tracked and the robot to move (so the noise matters)."""
    first = run_headless(load_scene("paper_room"), duration=30.0, seed=0, progress=False, observations="ideal")
    again = run_headless(load_scene("paper_room"), duration=30.0, seed=0, progress=False, observations="ideal")
    strip = lambda d: {k: v for k, v in d.items() if k not in TIMING_KEYS}  # noqa: E731
    assert first["distance_m"] > 0.5 and first["triangulation_rmse_m"] is not None
    assert strip(again) == strip(first)
    other = run_headless(load_scene("paper_room"), duration=30.0, seed=1, progress=False, observations="ideal")
    assert other["triangulation_rmse_m"] != first["triangulation_rmse_m"]


def test_cli_prints_one_json_object():
    res = subprocess.run(
        [sys.executable, "-m", "app.cli", "headless", "--scene", "paper_room", "--duration", "20", "--seed", "3",
         "--observations", "ideal", "--json", "--no-record"],
        capture_output=True, text=True, timeout=300,
    )
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 1
    summary = json.loads(lines[0])
    assert set(summary) >= REQUIRED_KEYS and summary["duration_s"] == 20.0 and summary["seed"] == 3


def test_cli_bad_flags_exit_2_without_traceback(tmp_path):
    res = subprocess.run([sys.executable, "-m", "app.cli", "headless", "--scene", str(tmp_path / "nope.toml")],
                         capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.strip() == f"viewpoint: error: {tmp_path / 'nope.toml'}: file not found"
    res = subprocess.run([sys.executable, "-m", "app.cli", "headless", "--duration", "-3"], capture_output=True,
                         text=True)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "argument --duration: must be a finite number in" in res.stderr


def test_progress_bar_draws_on_a_terminal_and_stays_silent_otherwise():
    import io

    from app.headless import ProgressBar

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Terminal()
    bar = ProgressBar(10.0, stream=tty, label="paper_room")
    for t in (0.0, 2.5, 2.55, 10.0):
        bar.update(t)
    bar.close()
    out = tty.getvalue()
    assert out.count("\r") == 3  # 0 %, 25 %, 100 %: a redraw only when the percentage changes
    assert "paper_room [#########################] 100%" in out and out.endswith("\n")
    pipe = io.StringIO()
    silent = ProgressBar(10.0, stream=pipe)
    silent.update(5.0)
    silent.close()
    assert pipe.getvalue() == ""
