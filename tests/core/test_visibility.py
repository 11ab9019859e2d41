"""Line of sight on the grid against a brute-force sampled reference, and the fast visibility map against tracing
every cell."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import grazes_a_corner

from core.grid import GridSpec
from core.scene import load_scene
from core.visibility import _clear, line_of_sight, visible_from
from drivers.sim.subject import SubjectWalk


def traced_everywhere(occupied: np.ndarray, g: GridSpec, point) -> np.ndarray:
    """Reference: the exact traversal from ``point`` (world m) to every free cell centre, one cell at a time."""
    gx, gy = g.to_grid_units(point)
    out = np.zeros(g.shape, dtype=bool)
    for iy, ix in np.argwhere(~occupied):
        out[iy, ix] = _clear(occupied, float(gx), float(gy), ix + 0.5, iy + 0.5)
    return out


# Where the target sits in its cell: anywhere, at the centre, on a corner, on an edge. Centres, corners and edges
# make sight lines run exactly through cell corners, where the traversal's tie rule decides.
PLACEMENTS = ("anywhere", "centre", "corner", "edge")


def sampled_clear(occupied, g, a, b, n=4000) -> bool:
    """Reference: sample the open segment densely; blocked if any sample lies strictly inside an obstacle cell."""
    a, b = np.asarray(a), np.asarray(b)
    t = np.linspace(0, 1, n)[1:-1, None]
    u = g.to_grid_units(a + t * (b - a))
    frac = u - np.floor(u)
    # Skip samples within rounding distance of a cell edge, where the two methods may legitimately differ.
    interior = np.minimum(frac.min(axis=1), 1 - frac.max(axis=1)) >= 1e-6
    cells = np.floor(u[interior]).astype(int)
    return not occupied[cells[:, 1], cells[:, 0]].any()


@given(st.integers(0, 10_000))
@settings(max_examples=25, deadline=None)
def test_visible_from_matches_sampling(seed):
    rng = np.random.default_rng(seed)
    g = GridSpec(shape=(9, 12), resolution=0.5)
    occupied = rng.random(g.shape) < 0.15
    free = np.argwhere(~occupied)
    iy, ix = free[rng.integers(len(free))]
    target = g.cell_center(ix, iy) + rng.uniform(-0.2, 0.2, 2)
    vis = visible_from(occupied, g, target)
    for jy in range(g.ny):
        for jx in range(g.nx):
            if occupied[jy, jx]:
                assert not vis[jy, jx]
                continue
            ref = sampled_clear(occupied, g, target, g.cell_center(jx, jy))
            # Rays that graze a cell corner are ambiguous; the exact traversal and sampling may differ only there.
            if vis[jy, jx] != ref:
                assert grazes_a_corner(g, target, g.cell_center(jx, jy)), (jx, jy)


def test_wall_blocks_and_gap_sees():
    g = GridSpec(shape=(10, 10), resolution=1.0)
    occupied = np.zeros(g.shape, bool)
    occupied[:, 5] = True
    occupied[4, 5] = False  # a door
    vis = visible_from(occupied, g, (2.5, 4.5))
    assert vis[4, 8] and not vis[0, 8] and not vis[9, 9]
    assert line_of_sight(occupied, g, (2.5, 4.5), (8.5, 4.5))
    assert not line_of_sight(occupied, g, (2.5, 1.5), (8.5, 1.5))


def test_target_inside_obstacle_or_outside_sees_nothing():
    g = GridSpec(shape=(4, 4), resolution=1.0)
    occupied = np.zeros(g.shape, bool)
    occupied[1, 1] = True
    assert not visible_from(occupied, g, (1.5, 1.5)).any()
    assert not visible_from(occupied, g, (-1.0, 1.5)).any()
    assert not line_of_sight(occupied, g, (0.5, 0.5), (1.5, 1.5))


@pytest.mark.parametrize("size", [1, 2])
def test_tiny_grids(size):
    g = GridSpec(shape=(size, size), resolution=1.0)
    vis = visible_from(np.zeros(g.shape, bool), g, (0.5, 0.5))
    assert vis.all()


@given(
    st.integers(0, 2**32 - 1),
    st.integers(1, 30),
    st.integers(1, 30),
    st.floats(0.0, 0.6),
    st.sampled_from(PLACEMENTS),
)
@settings(max_examples=300, deadline=None)
def test_visibility_map_equals_tracing_every_cell(seed, nx, ny, density, placement):
    rng = np.random.default_rng(seed)
    g = GridSpec(shape=(ny, nx), resolution=1.0)
    occupied = rng.random(g.shape) < density
    u = rng.uniform(0, (nx, ny))
    u = {"anywhere": u, "centre": np.floor(u) + 0.5, "corner": np.floor(u), "edge": (np.floor(u[0]), u[1])}[placement]
    ix, iy = int(u[0]), int(u[1])
    occupied[iy, ix] = False
    np.testing.assert_array_equal(visible_from(occupied, g, u), traced_everywhere(occupied, g, u))


@pytest.mark.parametrize("name", ["paper_room", "l_room", "two_rooms", "office"])
def test_visibility_map_equals_tracing_on_shipped_scenes(name):
    scene = load_scene(name)
    occupied = scene.obstacle_mask()
    walk = SubjectWalk(scene.subject)
    for t in np.linspace(0.0, walk.end_time, 6):
        target = walk.position(float(t))
        np.testing.assert_array_equal(
            visible_from(occupied, scene.grid, target), traced_everywhere(occupied, scene.grid, target)
        )


@pytest.mark.parametrize(
    "point", [(math.nan, 1.0), (1.0, math.inf), (-math.inf, 0.0), (1e308, 1e308), (-3.0, 2.0), (4.0, 2.0)]
)
def test_bad_or_outside_points_see_nothing(point):
    g = GridSpec(shape=(4, 4), resolution=1.0)
    assert not visible_from(np.zeros(g.shape, bool), g, point).any()


def test_point_whose_cell_rounds_past_the_far_edge_sees_nothing():
    g = GridSpec(shape=(5, 5), resolution=0.7)
    edge = math.nextafter(g.extent[1], 0.0)  # inside the map, but (x - ox) / res rounds up to nx
    assert g.contains_point((edge, edge)) and g.world_to_cell((edge, edge)) == (5, 5)
    assert not visible_from(np.zeros(g.shape, bool), g, (edge, edge)).any()


def test_map_of_another_shape_is_refused():
    g = GridSpec(shape=(4, 5), resolution=1.0)
    with pytest.raises(ValueError, match="occupied has shape"):
        visible_from(np.zeros((5, 4), bool), g, (1.5, 1.5))


def test_the_corner_graze_check_sees_a_pass_sampling_missed():
    g = GridSpec(shape=(9, 12), resolution=0.5)
    target = np.array([1.84510448, 3.14187419])
    assert grazes_a_corner(g, target, g.cell_center(10, 2))
    assert not grazes_a_corner(g, g.cell_center(1, 1), g.cell_center(1, 5))  # along a column of centres
