"""Shift-drag map editing in a real headless Chromium (fixtures and helpers from ``test_console_browser.py``).

Shows: viser's own click ray for a screen point meets the floor where the console's projection of that screen point
does; a real shift-drag with the mouse (Shift held, down, move, up) over an empty part of the room adds exactly the
cells whose centres lie in the dragged box, and the plan's c-space grows; the same drag in a remove mode clears them;
a plain click still edits a single cell. Screenshot: ``test-output/console_drag.png``.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import viser.transforms as vtf
from support import console_browser_module

_base = console_browser_module()  # skips this module too when Playwright or Chromium is missing

from app.console.layers import ray_to_ground, screen_ray  # noqa: E402 (after the base module's skips)

browser = _base.browser
wait_for = _base.wait_for
OUTPUT = _base.SCREENSHOTS

#: An empty patch of the paper room (ix 15..18, iy 10..12), clear of the desks, the camera and the robot's start.
#: Free cells off every line of sight from the stationary camera to the person's walk: an edit there must not hide
#: the person (the tracker would then hold in SEARCHING and, rightly, make no new plan for the test to check).
FREE_X, FREE_Y = range(15, 19), range(10, 13)


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    c = _base._serve("ideal", tmp_path_factory.mktemp("scenes"))
    yield c
    c.stop()


@pytest.fixture(scope="module")
def page(browser, console):
    page, _ = _base._open(browser, console)
    yield page
    page.close()


def _pick_tool(page, panel, tool: str) -> None:
    page.get_by_role("tab", name="Map").click()
    page.get_by_label("Click tool").click()
    page.get_by_role("option", name=tool, exact=True).click()
    assert wait_for(lambda: panel.tool == tool, 5.0)


def _shift_drag(page, a: tuple[float, float], b: tuple[float, float]) -> None:
    page.keyboard.down("Shift")
    page.mouse.move(*a)
    page.mouse.down()
    for k in range(1, 9):  # several moves, as a hand does; the client draws the box as it goes
        page.mouse.move(a[0] + (b[0] - a[0]) * k / 8, a[1] + (b[1] - a[1]) * k / 8)
    page.mouse.up()
    page.keyboard.up("Shift")


def _cells_in_page_box(console, page, lo, hi, margin: float) -> set[tuple[int, int]]:
    """Cells whose centres project (with the browser's camera) at least ``margin`` px inside (margin > 0) or not
    more than -margin px outside (margin < 0) the page-pixel box lo..hi. Same projection as ``_screen_point``, with
    the canvas box read once (each read is a round trip to a page rendering at a few frames a second)."""
    grid = console.scene.grid
    cam = next(iter(console.panels.values())).client.camera
    R = vtf.SO3(np.asarray(cam.wxyz)).as_matrix()
    box = page.locator("canvas").first.bounding_box()
    f = (box["height"] / 2) / math.tan(cam.fov / 2)
    out = set()
    for iy in range(grid.ny):
        for ix in range(grid.nx):
            cx, cy = grid.cell_center(ix, iy)
            pc = R.T @ (np.array([cx, cy, 0.0]) - cam.position)
            px = box["x"] + box["width"] / 2 + f * pc[0] / pc[2]
            py = box["y"] + box["height"] / 2 + f * pc[1] / pc[2]
            if lo[0] + margin <= px <= hi[0] - margin and lo[1] + margin <= py <= hi[1] - margin:
                out.add((ix, iy))
    return out


def test_viser_click_rays_meet_the_floor_where_the_projection_does(page, console):
    events = []
    console.server.scene.on_click()(events.append)
    panel = next(iter(console.panels.values()))
    assert panel.tool == "off"
    box = page.locator("canvas").first.bounding_box()
    cam = panel.client.camera
    for fx, fy in ((0.55, 0.5), (0.3, 0.4), (0.6, 0.8), (0.12, 0.9)):  # left of the control panel
        n = len(events)
        page.mouse.click(box["x"] + fx * box["width"], box["y"] + fy * box["height"])
        assert wait_for(lambda n=n: len(events) > n, 10.0)
        e = events[-1]
        theirs = ray_to_ground(e.ray_origin, e.ray_direction)
        mine = ray_to_ground(*screen_ray(cam.position, cam.wxyz, cam.fov, cam.aspect, e.screen_pos))
        assert e.screen_pos == pytest.approx((fx, fy), abs=2.0 / box["height"]), "origin top-left, 0..1"
        assert np.allclose(mine, theirs, atol=2e-3), (mine, theirs)
    console.server.scene.remove_click_callback(events.append)


def test_a_shift_drag_adds_then_removes_the_cells_in_the_box(page, console):
    runtime = console.runtime
    panel = next(iter(console.panels.values()))
    occupied = runtime.pipeline.occupied
    assert not occupied[FREE_Y.start:FREE_Y.stop, FREE_X.start:FREE_X.stop].any()
    before_map = occupied.copy()
    assert wait_for(lambda: runtime.snapshot.plan is not None, 10.0)
    before_plan = runtime.snapshot.plan
    _pick_tool(page, panel, "add rectangle")
    grid = console.scene.grid
    x0, y0 = grid.cell_center(FREE_X.start, FREE_Y.start) - 0.1
    x1, y1 = grid.cell_center(FREE_X.stop - 1, FREE_Y.stop - 1) + 0.1
    # Screen corners from the near-left and far-right floor points; the screen box is axis-aligned on screen.
    near_left = _base._screen_point(console, page, (float(x0), float(y0), 0.0))
    far_right = _base._screen_point(console, page, (float(x1), float(y1), 0.0))
    lo = (min(near_left[0], far_right[0]), min(near_left[1], far_right[1]))
    hi = (max(near_left[0], far_right[0]), max(near_left[1], far_right[1]))
    surely_in = _cells_in_page_box(console, page, lo, hi, 3.0)
    maybe_in = _cells_in_page_box(console, page, lo, hi, -3.0)
    assert len(surely_in) >= 6 and not any(before_map[iy, ix] for ix, iy in maybe_in)

    _shift_drag(page, near_left, far_right)
    assert wait_for(lambda: all(runtime.pipeline.occupied[iy, ix] for ix, iy in surely_in), 10.0)
    time.sleep(0.3)
    edited_at = runtime.now()
    added = {(int(ix), int(iy)) for iy, ix in zip(*np.nonzero(runtime.pipeline.occupied & ~before_map), strict=True)}
    assert surely_in <= added <= maybe_in, (sorted(added), sorted(surely_in))
    assert panel.corner is None, "a drag is not taken as a rectangle's first corner"
    # A plan begun after the edit (its stamp is when it read the map): one under way during the drag, on a loaded
    # machine, can land later with the old map.
    assert wait_for(lambda: runtime.snapshot.plan.stamp > max(edited_at, before_plan.stamp + 0.3), 10.0)
    assert runtime.snapshot.plan.cspace.sum() > before_plan.cspace.sum(), "the plan is made on the edited map"
    time.sleep(1.5)  # let the new obstacle mesh and ground image reach the browser before the picture
    OUTPUT.mkdir(exist_ok=True)
    page.screenshot(path=str(OUTPUT / "console_drag.png"))

    _pick_tool(page, panel, "remove cell")
    _shift_drag(page, near_left, far_right)
    assert wait_for(lambda: np.array_equal(runtime.pipeline.occupied, before_map), 10.0), "the drag clears them"


def test_plain_clicks_still_edit_one_cell(page, console):
    runtime = console.runtime
    panel = next(iter(console.panels.values()))
    _pick_tool(page, panel, "add cell")
    cell = (6, 12)
    assert not runtime.pipeline.occupied[cell[1], cell[0]]
    before = runtime.pipeline.occupied.copy()
    cx, cy = console.scene.grid.cell_center(*cell)
    page.mouse.click(*_base._screen_point(console, page, (float(cx), float(cy), 0.0)))
    assert wait_for(lambda: runtime.pipeline.occupied[cell[1], cell[0]], 10.0)
    time.sleep(0.3)
    assert (runtime.pipeline.occupied != before).sum() == 1, "one click, one cell"
