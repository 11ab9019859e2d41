"""Scenes with many observers: ``[[stationary_cameras]]`` and ``[[robots]]`` arrays, ``[team]``, and the single
tables of today, which still load to the same Scene."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.console.scenefile import scene_to_toml
from core.errors import SceneError
from core.scene import CameraSpec, RobotSpec, TeamSpec, load_scene, parse_scene

HEAD = """
name = "t"
[grid]
resolution_m = 0.5
cells = [20, 16]
[[obstacles]]
name = "box"
rect_m = [4.0, 4.0, 5.0, 5.0]
[subject]
waypoints_m = [[2.0, 6.5], [8.0, 6.5]]
"""

CAMERAS = """
[[stationary_cameras]]
name = "left"
position_m = [0.75, 0.75]
[[stationary_cameras]]
position_m = [9.25, 0.75]
yaw_rad = 1.0
"""

ROBOTS = """
[[robots]]
name = "a"
start_m = [3.0, 1.5]
[[robots]]
name = "b"
start_m = [7.0, 1.5]
max_speed_mps = 0.4
"""

MANY = HEAD + CAMERAS + ROBOTS


def load(text: str, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return load_scene(path)


def test_arrays_load_every_observer_in_file_order(tmp_path):
    scene = load(MANY, tmp_path)
    assert [c.name for c in scene.cameras] == ["left", "stationary2"]  # unnamed: the default with its number
    assert scene.cameras[1] == CameraSpec(position=(9.25, 0.75), yaw=1.0, name="stationary2")
    assert [r.name for r in scene.robots] == ["a", "b"]
    assert scene.robots[1].max_speed == 0.4 and scene.robots[1].start == (7.0, 1.5)
    # Single-observer code keeps working: the first of each is camera and robot.
    assert scene.camera is scene.cameras[0] and scene.robot is scene.robots[0]
    assert scene.team == TeamSpec()


def test_single_tables_still_load_as_one_observer_each():
    scene = load_scene("paper_room")
    assert scene.cameras == (scene.camera,) and scene.robots == (scene.robot,)
    assert scene.camera.name == "stationary" and scene.robot.name == "robot"
    assert scene.extra_cameras == () and scene.extra_robots == ()


def test_one_entry_arrays_equal_the_single_tables(tmp_path):
    single = load(HEAD + "[stationary_camera]\nposition_m = [0.75, 0.75]\n[robot]\nstart_m = [3.0, 1.5]\n", tmp_path)
    arrays = load(HEAD + "[[stationary_cameras]]\nposition_m = [0.75, 0.75]\n[[robots]]\nstart_m = [3.0, 1.5]\n",
                  tmp_path)
    assert arrays == single


def test_the_shipped_two_teams_scene_has_two_cameras_and_two_robots():
    scene = load_scene("two_teams")
    assert len(scene.cameras) == 2 and len(scene.robots) == 2
    assert scene.team.margin == 0.5
    cspace = scene.cspace_mask()
    for robot in scene.robots:
        ix, iy = scene.grid.world_to_cell(robot.start)
        assert not cspace[iy, ix]
    a, b = scene.robots
    assert math.dist(a.start, b.start) >= scene.team.keep_apart(a, b)


def test_keep_apart_is_both_radii_and_the_margin():
    a = RobotSpec(start=(0.0, 0.0), footprint=(0.6, 0.8), inflation=0.1)  # radius 0.5 + 0.1
    b = RobotSpec(start=(0.0, 0.0), footprint=(0.3, 0.4), inflation=0.0)  # radius 0.25
    assert TeamSpec(margin=0.2).keep_apart(a, b) == pytest.approx(0.6 + 0.25 + 0.2)


def edit(old: str, new: str) -> str:
    assert old in MANY
    return MANY.replace(old, new)


BAD = [
    ("both forms of cameras", MANY + "[stationary_camera]\nposition_m = [1.0, 1.0]\n",
     "stationary_cameras: give either [stationary_camera] or [[stationary_cameras]], not both"),
    ("both forms of robots", MANY + "[robot]\nstart_m = [5.0, 1.0]\n",
     "robots: give either [robot] or [[robots]], not both"),
    ("no robot at all", HEAD + CAMERAS, "robot: missing required field"),
    ("empty array", 'robots = []\n' + HEAD + CAMERAS,
     "robots: the number of entries must be an integer in [1, 8], got 0"),
    ("not an array", "robots = 3\n" + HEAD + CAMERAS, "robots: expected an array of tables ([[robots]]), got int"),
    ("entry not a table", "robots = [1, 2]\n" + HEAD + CAMERAS, "robots[0]: must be a table, got int"),
    ("duplicate robot name", edit('name = "b"', 'name = "a"'), "robots[1].name: 'a' is already the name of robots[0]"),
    ("robot named like a camera", edit('name = "b"', 'name = "left"'),
     "robots[1].name: 'left' is already the name of stationary_cameras[0]"),
    ("name not a string", edit('name = "b"', "name = 7"), "robots[1].name: expected a string"),
    ("two-line name", edit('name = "b"', 'name = "b\\nc"'), "robots[1].name"),
    ("second robot in the box", edit("start_m = [7.0, 1.5]", "start_m = [4.5, 4.5]"),
     "robots[1].start_m: the robot's footprint overlaps an obstacle at the start"),
    ("second camera in the box", edit("position_m = [9.25, 0.75]", "position_m = [4.5, 4.5]"),
     "stationary_cameras[1].position_m: the camera is inside an obstacle"),
    ("second camera outside", edit("position_m = [9.25, 0.75]", "position_m = [19.0, 0.75]"),
     "stationary_cameras[1].position_m: [19, 0.75] is outside the map"),
    ("robots too close", edit("start_m = [7.0, 1.5]", "start_m = [3.9, 1.5]"),
     "robots[1].start_m: starts 0.90 m from 'a', closer than their radii and team.margin_m"),
    ("robot speed NaN", edit("max_speed_mps = 0.4", "max_speed_mps = nan"),
     "robots[1].max_speed_mps: must be a finite number in [0.01, 5] m/s, got nan"),
    ("unknown robot key", edit("max_speed_mps = 0.4", "speeed = 0.4"), "robots[1].speeed: unknown key"),
    ("margin negative", MANY + "[team]\nmargin_m = -0.1\n", "team.margin_m: must be a finite number in [0, 2] m"),
    ("margin inf", MANY + "[team]\nmargin_m = inf\n", "team.margin_m: must be a finite number in [0, 2] m, got inf"),
    ("margin huge", MANY + "[team]\nmargin_m = 1e308\n", "team.margin_m: must be a finite number in [0, 2] m"),
    ("margin a string", MANY + '[team]\nmargin_m = "wide"\n', "team.margin_m: expected a number"),
    ("unknown team key", MANY + "[team]\nmargins_m = 0.1\n", "team.margins_m: unknown key"),
    ("margin too wide for the starts",
     edit("start_m = [7.0, 1.5]", "start_m = [5.5, 1.5]") + "[team]\nmargin_m = 2.0\n",
     "robots[1].start_m: starts 2.50 m from 'a', closer than their radii and team.margin_m (2.93 m)"),
]


@pytest.mark.parametrize("case,text,expected", BAD, ids=[b[0] for b in BAD])
def test_bad_observers_give_one_line_naming_file_and_field(case, text, expected, tmp_path):
    with pytest.raises(SceneError) as info:
        load(text, tmp_path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(tmp_path / "s.toml") + ": ")
    assert expected in message


def test_too_many_robots_are_refused_before_any_is_parsed(tmp_path):
    many = "".join(f"[[robots]]\nstart_m = [{1.0 + 0.9 * i}, 1.5]\n" for i in range(9))
    with pytest.raises(SceneError, match=r"robots: the number of entries must be an integer in \[1, 8\], got 9"):
        load(HEAD + CAMERAS + many, tmp_path)
    cams = "".join(f"[[stationary_cameras]]\nposition_m = [{0.5 + 0.5 * i}, 0.5]\n" for i in range(17))
    with pytest.raises(SceneError, match=r"stationary_cameras: the number of entries .* got 17"):
        load(HEAD + cams + ROBOTS, tmp_path)


def test_saved_scene_keeps_every_observer_and_the_team(tmp_path):
    scene = load(MANY + "[team]\nmargin_m = 0.45\n", tmp_path)
    text = scene_to_toml(scene, scene.obstacle_mask())
    again = parse_scene(text, source=scene.source)
    assert again.cameras == scene.cameras and again.robots == scene.robots and again.team == scene.team
    assert "[[robots]]" in text and "[robot]\n" not in text


def test_saved_single_observer_scene_keeps_the_single_tables():
    scene = load_scene("paper_room")
    text = scene_to_toml(scene, scene.obstacle_mask())
    assert "[robot]" in text and "[[robots]]" not in text and "[team]" not in text
    again = parse_scene(text, source=scene.source)
    assert again.cameras == scene.cameras and again.robots == scene.robots
    assert np.array_equal(again.obstacle_mask(), scene.obstacle_mask())


SIGMA_CAMERAS = """
[[stationary_cameras]]
name = "left"
position_m = [0.75, 0.75]
heading_sigma_deg = 0.5
[[stationary_cameras]]
position_m = [9.25, 0.75]
"""


def test_each_observer_has_its_heading_sigma_in_radians_defaulting_to_one_degree(tmp_path):
    scene = load(HEAD + SIGMA_CAMERAS + ROBOTS.replace('name = "b"', 'name = "b"\nheading_sigma_deg = 2.0'),
                 tmp_path)
    assert [c.heading_sigma for c in scene.cameras] == [math.radians(0.5), math.radians(1.0)]
    assert [r.heading_sigma for r in scene.robots] == [math.radians(1.0), math.radians(2.0)]
    # The console's save writes it back: the saved scene loads to the same observers.
    again = load(scene_to_toml(scene, scene.obstacle_mask()), tmp_path)
    assert again.cameras == scene.cameras and again.robots == scene.robots


@pytest.mark.parametrize("bad", ["nan", "inf", "-1.0", "0.0", "0.001", "46.0", "1e300", '"one"', "true", "[1.0]"])
def test_a_heading_sigma_outside_its_bound_or_not_a_number_is_one_line_naming_it(tmp_path, bad):
    for text in (HEAD + SIGMA_CAMERAS.replace("0.5", bad),
                 HEAD + CAMERAS + ROBOTS.replace('name = "a"', f'name = "a"\nheading_sigma_deg = {bad}')):
        with pytest.raises(SceneError) as err:
            load(text, tmp_path)
        message = str(err.value)
        assert "heading_sigma_deg" in message and "\n" not in message
