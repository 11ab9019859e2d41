"""Shift-drag editing of the map: a screen rectangle (viser's rect select) is cast onto the floor with the tab's camera.

Shows: the screen-to-floor projection of a known camera (straight down from a height) gives the expected cells, north
at the top of the screen; the rays agree with the ones viser's client casts for clicks (three.js ``setFromCamera``
rebuilt here from the projection matrix); on a tilted camera the chosen cells are exactly those whose centres fall in
the dragged box on screen; through the wire, a shift-drag adds or removes cells by the Map tab's tool, does nothing
with the tool off, and is refused for a read-only tab.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import viser.transforms as vtf
from support import wait_for

from app.benchmarks.console import WireClient, camera_message
from app.console.layers import (
    quad_cells,
    ray_to_ground,
    screen_ray,
    screen_rect_to_ground,
)
from app.console.security import Access

#: Looking straight down: camera x = world x (right), camera y (down the screen) = world -y, forward = world -z.
DOWN = (0.0, 1.0, 0.0, 0.0)




def look_at_wxyz(position, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """R_world_camera (OpenCV: x right, y down, z forward) of a camera at ``position`` aimed at ``target``."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return vtf.SO3.from_matrix(np.stack([x, y, z], axis=1)).wxyz


def threejs_click_ray(position, wxyz, fov, aspect, uv, near=0.01, far=1000.0):
    """The ray viser's client sends for a click at ``uv``: ``Raycaster.setFromCamera`` on a PerspectiveCamera.

    ndcFromPointerXy gives (2u - 1, 1 - 2v); setFromCamera unprojects (ndc, 0.5) through the inverse projection and
    the camera's world matrix (OpenGL frame: x right, y up, looking down -z = OpenCV's frame turned about x).
    """
    f = 1.0 / math.tan(fov / 2.0)
    proj = np.array([
        [f / aspect, 0, 0, 0],
        [0, f, 0, 0],
        [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
        [0, 0, -1, 0],
    ])
    world_gl = np.eye(4)
    world_gl[:3, :3] = vtf.SO3(np.asarray(wxyz)).as_matrix() @ np.diag([1.0, -1.0, -1.0])
    world_gl[:3, 3] = position
    ndc = np.array([2 * uv[0] - 1, 1 - 2 * uv[1], 0.5, 1.0])
    p = world_gl @ np.linalg.inv(proj) @ ndc
    p = p[:3] / p[3]
    d = p - np.asarray(position)
    return tuple(position), tuple(d / np.linalg.norm(d))


def project(position, wxyz, fov, aspect, world) -> tuple[float, float] | None:
    """Normalised screen point (u right, v down, 0..1) of a world point, or None behind the camera."""
    pc = vtf.SO3(np.asarray(wxyz)).as_matrix().T @ (np.asarray(world) - np.asarray(position))
    if pc[2] <= 0:
        return None
    t = math.tan(fov / 2.0)
    return 0.5 + pc[0] / pc[2] / (2 * t * aspect), 0.5 + pc[1] / pc[2] / (2 * t)


# ---- geometry


def test_straight_down_a_centred_box_maps_to_the_cells_under_it(scene):
    grid = scene.grid
    h, fov = 5.0, 2 * math.atan(3.15 / 5.0)  # the whole 6.3 m room fills the (square) screen
    pos = (3.15, 3.15, h)  # above the centre of cell (10, 10)
    assert screen_ray(pos, DOWN, fov, 1.0, (0.5, 0.5))[1] == pytest.approx((0.0, 0.0, -1.0))
    a = 0.45 / 6.3  # a box 0.9 m wide on the floor: centres within 0.45 m of (3.15, 3.15)
    quad = screen_rect_to_ground(pos, DOWN, fov, 1.0, (0.5 - a, 0.5 - a), (0.5 + a, 0.5 + a))
    assert np.allclose(quad, ((2.7, 3.6), (3.6, 3.6), (3.6, 2.7), (2.7, 2.7)))  # top of the screen is north
    assert set(quad_cells(grid, quad)) == {(ix, iy) for ix in (9, 10, 11) for iy in (9, 10, 11)}
    # Off centre: u right = +x, v down = -y. x = 6.3 u, y = 6.3 (1 - v).
    quad = screen_rect_to_ground(pos, DOWN, fov, 1.0, (0.6, 0.1), (0.7, 0.2))
    assert set(quad_cells(grid, quad)) == {(13, 17), (14, 17), (13, 18), (14, 18)}
    # A wide screen (aspect 2) sees twice as far sideways for the same u.
    quad = screen_rect_to_ground(pos, DOWN, fov, 2.0, (0.5, 0.5 - a), (0.5 + a / 2, 0.5 + a))
    assert quad[1][0] == pytest.approx(3.6)
    # Boxes past the map are clipped to the grid; a box above the horizon is refused.
    quad = screen_rect_to_ground(pos, DOWN, fov * 1.6, 1.0, (0.0, 0.0), (1.0, 1.0))
    assert len(quad_cells(grid, quad)) == grid.nx * grid.ny
    level = look_at_wxyz((3.0, -1.0, 1.0), (3.0, 5.0, 1.0))
    assert screen_rect_to_ground((3.0, -1.0, 1.0), level, 1.0, 1.5, (0.4, 0.2), (0.6, 0.7)) is None


@pytest.mark.parametrize("uv", [(0.5, 0.5), (0.1, 0.9), (0.83, 0.62), (0.31, 0.47), (0.0, 1.0)])
def test_the_rays_are_the_ones_viser_casts_for_a_click(scene, uv):
    # The console's opening camera: from above and south, tilted, on a 16:10 canvas.
    pos, target = (4.03, 0.99, 5.42), (4.03, 2.96, 0.0)
    wxyz, fov, aspect = look_at_wxyz(pos, target), 1.3, 1.6
    mine = screen_ray(pos, wxyz, fov, aspect, uv)
    theirs = threejs_click_ray(pos, wxyz, fov, aspect, uv)
    assert mine[0] == pytest.approx(theirs[0])
    assert mine[1] == pytest.approx(theirs[1], abs=1e-9)
    assert ray_to_ground(*mine) == pytest.approx(ray_to_ground(*theirs), abs=1e-6)
    # And the round trip: the floor point projects back to the same screen point.
    g = ray_to_ground(*mine)
    assert project(pos, wxyz, fov, aspect, (g[0], g[1], 0.0)) == pytest.approx(uv, abs=1e-9)


def test_on_a_tilted_camera_the_cells_are_those_whose_centres_are_in_the_screen_box(scene):
    grid = scene.grid
    pos = (3.15, -2.0, 3.0)
    wxyz, fov, aspect = look_at_wxyz(pos, (3.15, 3.5, 0.0)), 1.1, 1.5
    smin, smax = (0.3, 0.35), (0.75, 0.8)
    quad = screen_rect_to_ground(pos, wxyz, fov, aspect, smin, smax)
    near_w, far_w = abs(quad[2][0] - quad[3][0]), abs(quad[1][0] - quad[0][0])
    assert far_w > 1.3 * near_w, "a trapezoid, wider far away: perspective, not a box"
    got = set(quad_cells(grid, quad))
    expected = set()
    for iy in range(grid.ny):
        for ix in range(grid.nx):
            c = grid.cell_center(ix, iy)
            u, v = project(pos, wxyz, fov, aspect, (c[0], c[1], 0.0))
            if smin[0] <= u <= smax[0] and smin[1] <= v <= smax[1]:
                expected.add((ix, iy))
    assert got == expected and len(got) > 20
    xs, ys = zip(*quad, strict=True)
    box = {(ix, iy) for ix in range(grid.nx) for iy in range(grid.ny)
           if min(xs) <= grid.cell_center(ix, iy)[0] <= max(xs) and min(ys) <= grid.cell_center(ix, iy)[1] <= max(ys)}
    assert got < box, "cells in the bounding box but outside the trapezoid are left alone"


# ---- through the wire


@pytest.fixture
def client(console):
    """A wire client whose camera looks straight down at the room from 5 m (the whole room fills the screen)."""
    wc = WireClient(console.port)
    assert wc.connected.wait(10.0) and not wc.error
    assert wait_for(lambda: len(console.panels) == 1, 5.0)
    panel = next(iter(console.panels.values()))
    cam = camera_message(look_at=(3.15, 3.15, 0.0))
    cam.update(position=(3.15, 3.15, 5.0), wxyz=DOWN, fov=2 * math.atan(3.15 / 5.0), image_width=800,
               image_height=800)
    wc.send(cam)
    assert wait_for(lambda: np.allclose(panel.client.camera.position, (3.15, 3.15, 5.0)), 3.0)
    yield wc, panel
    wc.close()


def gui_update(handle, value) -> dict:
    return {"type": "GuiUpdateMessage", "uuid": handle._impl.uuid, "updates": {"value": value}}


def drag_message(smin, smax, modifier="shift") -> dict:
    return {"type": "ScenePointerMessage", "event_type": "rect-select", "ray_origin": None, "ray_direction": None,
            "screen_pos": (tuple(smin), tuple(smax)), "modifier": modifier}


def test_a_shift_drag_adds_and_removes_the_cells_by_the_map_tool(console, client):
    wc, panel = client
    def occ():
        return console.runtime.pipeline.occupied
    cells = {(13, 17), (14, 17), (13, 18), (14, 18)}
    assert not any(occ()[iy, ix] for ix, iy in cells)
    before = occ().copy()
    wc.send(drag_message((0.6, 0.1), (0.7, 0.2)))  # tool off: nothing
    time.sleep(0.4)
    assert np.array_equal(occ(), before)
    wc.send(gui_update(panel.tool_input, "add rectangle"))
    assert wait_for(lambda: panel.tool == "add rectangle", 2.0)
    wc.send(drag_message((0.6, 0.1), (0.7, 0.2), modifier=None))  # a plain drag is not an edit (it orbits)
    time.sleep(0.4)
    assert np.array_equal(occ(), before)
    wc.send(drag_message((0.6, 0.1), (0.7, 0.2)))
    assert wait_for(lambda: all(occ()[iy, ix] for ix, iy in cells), 2.0)
    changed = {(int(ix), int(iy)) for iy, ix in zip(*np.nonzero(occ() != before), strict=True)}
    assert changed == cells, "exactly the cells under the box"
    assert wait_for(lambda: all(console.runtime.setup.world.occupied[iy, ix] for ix, iy in cells), 2.0)
    wc.send(gui_update(panel.tool_input, "remove cell"))
    assert wait_for(lambda: panel.tool == "remove cell", 2.0)
    wc.send(drag_message((0.635, 0.115), (0.695, 0.17)))  # a smaller box round the same four centres
    assert wait_for(lambda: np.array_equal(occ(), before), 2.0)


def test_a_read_only_tab_cannot_drag_edit(console, client):
    wc, panel = client
    wc.send(gui_update(panel.tool_input, "add cell"))
    assert wait_for(lambda: panel.tool == "add cell", 2.0)
    console.access = Access("192.0.2.1")  # as if bound off loopback: this tab has not entered the token
    submitted: list[object] = []
    real_submit = console.runtime.submit
    console.runtime.submit = lambda cmd: (submitted.append(cmd), real_submit(cmd))[1]
    before = console.runtime.pipeline.occupied.copy()
    wc.send(drag_message((0.4, 0.4), (0.6, 0.6)))
    time.sleep(0.5)
    assert submitted == [] and np.array_equal(console.runtime.pipeline.occupied, before)
