"""The scenario corpus (static_scenes/scenarios/), each run headless with vision against issue 10's criteria.

One test per scenario, so pytest-xdist spreads them over workers (``-n auto``). Each run is minutes of simulated
time rendered and matched at 10 Hz; the durations leave the robot time to settle after the scenario's last event.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from app.headless import run_headless
from core.scene import SCENES_DIR, load_scene

SCENARIOS = SCENES_DIR / "scenarios"

#: Simulated seconds per scenario: 60 s past its last event or the person's stop, whichever is later.
DURATIONS = {
    "paper_late_60": 120.0,
    "l_room_late_120": 180.0,
    "paper_distractor": 90.0,
    "two_rooms_occluder": 110.0,
    "paper_hide_pv": 90.0,
    "paper_hide_vp": 90.0,
    "paper_hide_v": 90.0,
    "paper_hide_p": 90.0,
    "office_hide": 90.0,
}


def test_a_late_start_idles_until_then_and_measures_from_then():
    s = run_headless(load_scene("paper_room"), duration=14.0, progress=False, start_tracking_at=5.0)
    assert s["tracking_started_s"] == pytest.approx(5.0)
    assert s["leaves"]["hold"] == 50  # idle for the first 5 s of 10 Hz cycles
    # Nothing is measured before tracking start + 10 s: these are null, as documented.
    assert s["visible_fraction"] is None and s["longest_blind_s"] is None and s["final_kappa_percentile"] is None
    assert sum(s["target_states"].values()) == s["cycles"] and s["wrong_fix_fraction"] == 0.0


def test_scripted_events_reach_the_map_the_world_and_the_settings(tmp_path: Path):
    text = (SCENES_DIR / "paper_room.toml").read_text() + """
[[events]]
at_s = 1.0
action = "add_obstacle"
obstacle = { name = "cart", rect_m = [0.3, 0.3, 0.9, 0.9], color = [60, 60, 60] }

[[events]]
at_s = 2.0
action = "set_ordering"
ordering = "v"

[[events]]
at_s = 3.0
action = "remove_obstacle"
name = "cart"
"""
    path = tmp_path / "events.toml"
    path.write_text(text)
    seen = {}

    def on_cycle(pipeline, world) -> None:
        seen[round(world.t, 1)] = (bool(world.occupied[1, 1]), pipeline.settings.ordering.value)

    s = run_headless(load_scene(path), duration=4.0, progress=False, on_cycle=on_cycle)
    assert seen[0.5] == (False, "precision_subject_to_visibility")
    assert seen[1.5] == (True, "precision_subject_to_visibility")
    assert seen[2.5] == (True, "visibility_only") and s["ordering"] == "visibility_only"
    assert seen[3.5][0] is False


def test_every_scenario_file_has_a_duration_and_the_corpus_covers_the_four_scenes():
    names = {path.stem for path in SCENARIOS.glob("*.toml")}
    assert names == set(DURATIONS)
    bases = {name.split("_")[0] for name in names}
    assert {"paper", "l", "two", "office"} <= bases
    orderings = {load_scene(SCENARIOS / f"{name}.toml").planner.ordering for name in names if "hide" in name}
    assert len(orderings) == 4


#: Scenarios known to miss a criterion, and why (strict: one that starts passing fails until it is taken off).
KNOWN_MISSES: dict[str, str] = {}


@pytest.mark.parametrize(
    "name",
    [pytest.param(n, marks=pytest.mark.xfail(reason=KNOWN_MISSES[n], strict=True)) if n in KNOWN_MISSES else n
     for n in sorted(DURATIONS)],
)
def test_scenario_meets_the_criteria(name: str) -> None:
    scene = load_scene(SCENARIOS / f"{name}.toml")
    s = run_headless(scene, duration=DURATIONS[name], seed=0, progress=False, observations="vision")
    assert s["collisions"] == 0
    assert s["min_clearance_m"] >= scene.robot.inflation, s["min_clearance_m"]
    assert s["wrong_fix_fraction"] <= 0.01, s["wrong_fix_fraction"]
    assert s["longest_blind_s"] <= 10.0, s["longest_blind_s"]
    assert s["final_kappa_percentile"] <= 0.10, s["final_kappa_percentile"]
    late = [e.at_s for e in scene.events if e.action.value == "start_tracking"]
    assert s["tracking_started_s"] == pytest.approx(late[0] if late else 0.0)
