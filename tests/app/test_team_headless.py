"""The headless team run (issue 13): two robots and two stationary cameras, no collision, better than either alone."""

from __future__ import annotations

import json
import math

import pytest

from app.cli import main
from app.team_headless import run_team, run_team_against_alone, with_robots
from core.errors import ViewpointError
from core.scene import load_scene

SCENE = load_scene("two_teams")


@pytest.fixture(scope="module")
def compared() -> dict:
    return run_team_against_alone(SCENE, duration=30.0, seed=0)


def test_two_robots_and_two_cameras_never_collide_and_keep_sight(compared):
    assert compared["robots"] == ["atrv_west", "atrv_east"] and compared["cameras"] == ["south_west", "south_east"]
    assert compared["collisions"] == 0 and compared["robot_contacts"] == 0 and compared["wall_bumps"] == 0
    assert compared["min_robot_gap_m"] > 0.0
    assert compared["visible_fraction"] >= 0.8
    assert compared["tracked_cycles"] > 250


def test_the_team_ends_better_conditioned_than_either_robot_alone(compared):
    team = compared["kappa_n_final"]
    assert compared["better_than_alone"]
    for name, alone in compared["alone"].items():
        assert alone["kappa_n_final"] is not None and team < alone["kappa_n_final"], name
        assert alone["collisions"] == 0


def test_all_observers_are_at_least_as_precise_as_the_best_pair(compared):
    """κₙ of every observer never exceeds that of any two of them (information only grows): checked on the run."""
    assert compared["kappa_n_final"] <= compared["best_pair_kappa_final"] * (1 + 1e-9)
    assert compared["kappa_n_mean"] <= compared["best_pair_kappa_mean"] * (1 + 1e-9)


def test_a_run_is_deterministic_for_a_seed():
    a = run_team(SCENE, duration=6.0, seed=5)
    b = run_team(SCENE, duration=6.0, seed=5)
    assert a == b


def test_with_robots_names_unknown_and_repeated_robots():
    assert [r.name for r in with_robots(SCENE, ["atrv_east"]).robots] == ["atrv_east"]
    with pytest.raises(ViewpointError, match="'nobody' is not a robot of two_teams"):
        with_robots(SCENE, ["nobody"])
    with pytest.raises(ViewpointError, match="named twice"):
        with_robots(SCENE, ["atrv_east", "atrv_east"])
    with pytest.raises(ViewpointError, match="at least one"):
        with_robots(SCENE, [])


@pytest.mark.parametrize("bad", [math.nan, -1.0, 1e9])
def test_run_team_refuses_an_unbounded_duration(bad):
    with pytest.raises(ViewpointError, match="duration: must be"):
        run_team(SCENE, duration=bad)


def test_cli_team_prints_one_json_object(capsys):
    assert main(["team", "--duration", "3", "--robots", "atrv_west", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["robots"] == ["atrv_west"] and summary["duration_s"] == 3.0


def test_cli_team_unknown_robot_is_one_line_and_exit_2(capsys):
    assert main(["team", "--robots", "nobody"]) == 2
    err = capsys.readouterr().err.strip()
    assert "'nobody' is not a robot of two_teams" in err and "\n" not in err


def test_cli_team_bad_duration_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["team", "--duration", "nan"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "--duration" in err and "\n" not in err


def test_check_scene_counts_the_observers_of_a_team_scene(capsys):
    assert main(["check-scene", "two_teams", "paper_room"]) == 0
    two, paper = capsys.readouterr().out.strip().split("\n")
    assert "4 waypoints, 2 stationary cameras, 2 robots, ordering" in two
    assert "robots" not in paper


def test_team_benchmark_reports_the_round_against_single_plans():
    from app.bench import available, run_benchmarks

    assert "team" in available()
    rows = run_benchmarks(["team"], quick=True)
    names = [r["name"] for r in rows]
    assert names == ["team round mean two_teams", "single plans mean two_teams", "team round p95 two_teams",
                     "single plans p95 two_teams"]
    assert all(r["value"] > 0.0 and r["rounds"] > 5 for r in rows)
    assert rows[0]["ratio_vs_singles"] == pytest.approx(rows[0]["value"] / rows[1]["value"], rel=1e-2)
