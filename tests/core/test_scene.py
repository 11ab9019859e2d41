"""Scene files: every shipped scene loads; every kind of bad file gives one line naming the file and the field."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import core.scene as scene_module
from core.errors import SceneError, SettingsError
from core.grid import GridSpec, inflate, inflation_reach
from core.limits import PLANNER_LIMITS
from core.scene import (
    SCENES_DIR,
    CameraSpec,
    Obstacle,
    Ordering,
    PlannerSpec,
    RobotSpec,
    SimulationSpec,
    SubjectSpec,
    load_scene,
    parse_scene,
    rasterize,
    rasterize_work,
)

SHIPPED = sorted(p.stem for p in SCENES_DIR.glob("*.toml"))

BASE = """
name = "t"
[grid]
resolution_m = 0.5
cells = [10, 8]
[[obstacles]]
name = "box"
rect_m = [2.0, 2.0, 3.0, 3.0]
[stationary_camera]
position_m = [0.75, 0.75]
[robot]
start_m = [4.0, 1.0]
[subject]
waypoints_m = [[1.0, 3.5], [4.5, 3.5]]
"""


def test_shipped_scenes_include_the_required_ones():
    assert {"paper_room", "l_room", "two_rooms", "office"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scene_loads(name):
    scene = load_scene(name)
    assert scene.obstacle_mask().shape == scene.grid.shape
    assert not scene.cspace_mask()[scene.grid.world_to_cell(scene.robot.start)[::-1]]


def test_paper_room_matches_the_paper():
    s = load_scene("paper_room")
    assert s.grid.shape == (21, 21) and s.grid.resolution == pytest.approx(0.30)
    assert s.grid.to_grid_units(s.camera.position) == pytest.approx((8, 3))
    assert s.grid.to_grid_units(s.robot.start) == pytest.approx((14.5, 3))
    assert s.planner.ordering is Ordering.PRECISION_SUBJECT_TO_VISIBILITY


def test_office_is_12_m_at_5_cm():
    s = load_scene("office")
    assert s.grid.shape == (240, 240) and s.grid.resolution == pytest.approx(0.05)


def test_base_scene_parses():
    s = parse_scene(BASE, "base.toml")
    assert s.name == "t" and s.obstacle_mask().sum() == 4


def edit(old: str, new: str) -> str:
    assert old in BASE
    return BASE.replace(old, new)


BAD = [
    ("missing field", edit('name = "t"\n', ""), "name: missing required field"),
    ("missing table", edit("[robot]\nstart_m = [4.0, 1.0]\n", ""), "robot: missing required field"),
    ("wrong type", edit("resolution_m = 0.5", 'resolution_m = "half"'), "grid.resolution_m: expected a number"),
    ("bool is not a number", edit("resolution_m = 0.5", "resolution_m = true"), "grid.resolution_m: expected a number"),
    ("negative", edit("resolution_m = 0.5", "resolution_m = -1"),
     "grid.resolution_m: must be a finite number in [0.005, 10] m, got -1"),
    ("unknown key", edit("[robot]\n", "[robot]\nspeeed = 3\n"), "robot.speeed: unknown key"),
    ("unknown top key", BASE + "\ncolour = 3\n", "colour: unknown key"),
    ("bad list", edit("cells = [10, 8]", "cells = [10]"), "grid.cells: expected a list of 2 integers"),
    ("outside", edit("position_m = [0.75, 0.75]", "position_m = [7.0, 0.75]"),
     "stationary_camera.position_m: [7, 0.75] is outside the map"),
    ("waypoint outside", edit("[4.5, 3.5]]", "[4.5, 30.5]]"), "subject.waypoints_m[1]: [4.5, 30.5] is outside the map"),
    ("obstacle outside", edit("rect_m = [2.0, 2.0, 3.0, 3.0]", "rect_m = [2.0, 2.0, 9.0, 3.0]"),
     "obstacles[0].rect_m: extends outside the map"),
    ("inverted rect", edit("rect_m = [2.0, 2.0, 3.0, 3.0]", "rect_m = [3.0, 2.0, 2.0, 3.0]"),
     "obstacles[0].rect_m: expected [x0, y0, x1, y1]"),
    ("two shapes", edit('name = "box"\n', 'name = "box"\ncircle_m = [1, 1, 0.2]\n'),
     "obstacles[0]: needs exactly one of"),
    ("camera in obstacle", edit("position_m = [0.75, 0.75]", "position_m = [2.5, 2.5]"),
     "stationary_camera.position_m: the camera is inside an obstacle"),
    ("robot in obstacle", edit("start_m = [4.0, 1.0]", "start_m = [2.5, 1.8]"),
     "robot.start_m: the robot's footprint overlaps an obstacle"),
    ("path through wall", edit("waypoints_m = [[1.0, 3.5], [4.5, 3.5]]", "waypoints_m = [[1.0, 2.5], [4.5, 2.5]]"),
     "subject.waypoints_m[0]: the path to waypoints_m[1] goes through an obstacle"),
    ("waypoint in obstacle", edit("[[1.0, 3.5], [4.5, 3.5]]", "[[1.0, 3.5], [2.5, 2.5]]"),
     "subject.waypoints_m[1]: the waypoint is inside an obstacle"),
    ("bad ordering", BASE + '[planner]\nordering = "sideways"\n', "planner.ordering: unknown ordering 'sideways'"),
    ("bad colour", edit('name = "box"\n', 'name = "box"\ncolor = [0, 0, 300]\n'),
     "obstacles[0].color: colour components must be in 0..255"),
    ("not toml", "this is [not toml", "not valid TOML"),
    ("cell outside", edit('rect_m = [2.0, 2.0, 3.0, 3.0]', 'cells = [[1, 1], [10, 1]]'),
     "obstacles[0].cells[1]: cell [10, 1] is outside the 10x8 grid"),
]


@pytest.mark.parametrize("case,text,expected", BAD, ids=[b[0] for b in BAD])
def test_bad_scene_gives_one_line_naming_file_and_field(case, text, expected, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    assert expected in message


def test_unreadable_files(tmp_path):
    with pytest.raises(SceneError, match="file not found"):
        load_scene(tmp_path / "absent.toml")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(SceneError, match=r"binary.toml: not valid UTF-8 \(byte 0\)$"):
        load_scene(binary)
    with pytest.raises(SceneError, match="cannot read file: a directory, expected a regular file"):
        load_scene(tmp_path)


def test_check_scene_cli_exit_codes(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(edit("cells = [10, 8]", "cells = 10"))
    run = [sys.executable, "-m", "app.cli", "check-scene"]
    ok = subprocess.run(run + [str(SCENES_DIR / "paper_room.toml")], capture_output=True, text=True, check=False)
    assert ok.returncode == 0 and "ok: paper_room" in ok.stdout
    res = subprocess.run(run + [str(bad)], capture_output=True, text=True, check=False)
    assert res.returncode == 2
    assert res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert lines == [f"viewpoint: error: {bad}: grid.cells: expected a list of 2 integers, got int 10"]
    assert "Traceback" not in res.stderr


def test_rect_on_cell_boundaries_covers_exactly_its_cells():
    """Edges on cell boundaries must not leak into the next cell through rounding (14 * 0.3 > 4.2 in floats)."""
    text = BASE.replace("resolution_m = 0.5", "resolution_m = 0.3").replace(
        "rect_m = [2.0, 2.0, 3.0, 3.0]", "rect_m = [0.9, 1.2, 2.1, 1.5]"
    ).replace("start_m = [4.0, 1.0]", "start_m = [2.5, 0.6]").replace(
        "waypoints_m = [[1.0, 3.5], [4.5, 3.5]]", "waypoints_m = [[1.0, 2.0], [2.5, 2.0]]"
    )
    mask = parse_scene(text, "edges.toml").obstacle_mask()
    assert sorted(map(tuple, np.argwhere(mask))) == [(4, 3), (4, 4), (4, 5), (4, 6)]


# --------------------------------------------------------------------------------------------------------------------
# Bounds, defaults and the size of derived work


@pytest.mark.parametrize("field_name", sorted(PLANNER_LIMITS))
def test_planner_settings_are_checked_against_the_shared_limits(field_name, tmp_path):
    limit = PLANNER_LIMITS[field_name]
    key = {"clearance": "clearance_m", "visibility_margin": "visibility_margin_m", "singular_band": "singular_band_m"}
    too_big = int(limit.maximum) + 1 if limit.integer else limit.maximum * 2
    with pytest.raises(SceneError) as info:
        parse_scene(BASE + f"[planner]\n{key.get(field_name, field_name)} = {too_big}\n", "p.toml")
    assert f"must be {limit.describe()}, got {too_big:g}" in str(info.value)


def test_absent_fields_take_the_dataclass_defaults():
    s = parse_scene(BASE + "[planner]\n[simulation]\n", "base.toml")
    assert s.robot == RobotSpec(start=(4.0, 1.0))
    assert s.camera == CameraSpec(position=(0.75, 0.75))
    assert s.subject == SubjectSpec(waypoints=((1.0, 3.5), (4.5, 3.5)))
    assert s.planner == PlannerSpec() and s.simulation == SimulationSpec()
    assert s.grid.origin == GridSpec((8, 10), 0.5).origin and s.obstacles[0].color == Obstacle("x").color


def test_bearing_noise_is_bounded_in_the_files_degrees():
    assert parse_scene(BASE + "[simulation]\nbearing_noise_deg = 45\n").simulation.bearing_noise == pytest.approx(
        math.pi / 4
    )
    with pytest.raises(SceneError, match=r"simulation.bearing_noise_deg: must be a finite number in \[0, 45\] deg"):
        parse_scene(BASE + "[simulation]\nbearing_noise_deg = 46\n")


def test_with_planner_validates_the_change():
    s = parse_scene(BASE)
    assert s.with_planner(c=1.0).planner.c == 1.0
    with pytest.raises(SettingsError, match="^c: must be a finite number"):
        s.with_planner(c=math.nan)


def reference_ids(grid: GridSpec, obstacles: tuple[Obstacle, ...]) -> np.ndarray:
    """The open-square coverage rule evaluated on every cell for every obstacle (no windows)."""
    ids = np.zeros(grid.shape, dtype=np.int16)
    xs, ys = grid.cell_centers()
    half, e = grid.resolution / 2.0, 1e-6 * grid.resolution
    for k, ob in enumerate(obstacles, start=1):
        if ob.rect is not None:
            x0, y0, x1, y1 = ob.rect
            hit = (xs + half > x0 + e) & (xs - half < x1 - e) & (ys + half > y0 + e) & (ys - half < y1 - e)
        else:
            cx, cy, r = ob.circle
            hit = np.hypot(np.maximum(np.abs(xs - cx) - half, 0), np.maximum(np.abs(ys - cy) - half, 0)) < r - e
        ids[hit] = k
    return ids


SHAPES = st.tuples(
    st.booleans(), st.floats(-2.0, 8.0), st.floats(-2.0, 8.0), st.floats(0.01, 4.0), st.floats(0.01, 4.0)
)


@settings(max_examples=200, deadline=None)
@given(shapes=st.lists(SHAPES, min_size=1, max_size=6), resolution=st.sampled_from([0.1, 0.17, 0.3, 0.5]))
def test_rasterizing_within_bounding_boxes_matches_the_whole_grid_rule(shapes, resolution):
    grid = GridSpec((int(4.0 / resolution), int(6.0 / resolution)), resolution, (-0.3, 0.2))
    obstacles = tuple(
        Obstacle("r", rect=(x, y, x + w, y + h)) if is_rect else Obstacle("c", circle=(x, y, w))
        for is_rect, x, y, w, h in shapes
    )
    assert np.array_equal(rasterize(grid, obstacles), reference_ids(grid, obstacles))
    assert rasterize_work(grid, obstacles) <= len(obstacles) * grid.shape[0] * grid.shape[1]


def test_rasterize_work_counts_only_the_bounding_boxes():
    grid = GridSpec((100, 100), 0.1)
    small = Obstacle("s", rect=(1.0, 1.0, 1.2, 1.2))  # 2 x 2 cells, plus one cell each way
    assert rasterize_work(grid, (small,) * 10) == 10 * 4 * 4
    assert rasterize_work(grid, (Obstacle("c", cells=((1, 1), (2, 2))),)) == 2


def brute_force_inflation(obstacles: np.ndarray, radius: float, resolution: float) -> np.ndarray:
    """Cells whose centre is closer than ``radius`` to an obstacle cell's square or to the outside of the map."""
    ny, nx = obstacles.shape
    out = np.zeros(obstacles.shape, dtype=bool)
    occupied = np.argwhere(obstacles)
    for iy in range(ny):
        for ix in range(nx):
            border = resolution * min(ix + 0.5, nx - ix - 0.5, iy + 0.5, ny - iy - 0.5)
            gaps = [border] + [
                resolution * math.hypot(max(abs(ix - ox) - 0.5, 0.0), max(abs(iy - oy) - 0.5, 0.0))
                for oy, ox in occupied
            ]
            out[iy, ix] = min(gaps) < radius
    return out


@settings(max_examples=150, deadline=None)
@given(
    cells=st.lists(st.lists(st.booleans(), min_size=1, max_size=7), min_size=1, max_size=7).filter(
        lambda rows: len({len(r) for r in rows}) == 1
    ),
    radius=st.floats(1e-3, 6.0),  # a robot always has a radius (at radius 0 the kernel is empty)
)
def test_inflate_marks_exactly_the_cells_within_the_radius(cells, radius):
    obstacles = np.array(cells, dtype=bool)
    assert np.array_equal(inflate(obstacles, radius, 1.0), brute_force_inflation(obstacles, radius, 1.0))


def test_a_radius_beyond_the_map_marks_everything_without_a_kernel():
    # A kernel for this radius would be 2e9 cells on a side; the whole map is within reach of its border anyway.
    assert inflate(np.zeros((300, 400), dtype=bool), 1e9, 0.01).all()


@pytest.mark.parametrize("radius, resolution", [(math.nan, 0.1), (math.inf, 0.1), (-1.0, 0.1), (0.5, 0.0)])
def test_inflation_reach_refuses_unusable_sizes(radius, resolution):
    with pytest.raises(ValueError, match="inflation needs a finite radius"):
        inflation_reach(radius, resolution)


def test_the_map_is_rasterised_once_per_scene_and_shared_read_only(monkeypatch: pytest.MonkeyPatch) -> None:
    scene = load_scene("office")
    calls = []
    monkeypatch.setattr(scene_module, "rasterize", lambda *args: calls.append(args) or rasterize(*args))
    fresh = dataclasses.replace(scene)  # a new instance: no cache yet
    masks = [fresh.obstacle_mask() for _ in range(3)]
    assert len(calls) == 1 and fresh.obstacle_ids() is fresh.obstacle_ids()
    assert not fresh.obstacle_ids().flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        fresh.obstacle_ids()[0, 0] = 1
    masks[0][0, 0] = not masks[0][0, 0]  # each caller's mask is its own to edit
    assert np.array_equal(masks[1], masks[2]) and not np.array_equal(masks[0], masks[1])


def test_a_changed_scene_rasterises_its_own_map() -> None:
    scene = load_scene("paper_room")
    scene.obstacle_mask()
    emptied = dataclasses.replace(scene, obstacles=())
    assert scene.obstacle_mask().any() and not emptied.obstacle_mask().any()
    assert emptied == dataclasses.replace(scene, obstacles=())  # the cache takes no part in equality
