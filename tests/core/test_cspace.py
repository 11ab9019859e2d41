"""The configuration space keeps its promise: a robot whose centre lies within half a cell of a free cell's centre,
at any heading, is at least the inflation margin from every obstacle (issue 10, item 5); and a 1.4 m door stays
passable."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from core.footprint import cspace_radius, footprint_clearance
from core.grid import GridSpec, inflate
from core.objectives import component_of
from core.scene import RobotSpec, load_scene

ROBOT = RobotSpec(start=(0.0, 0.0))  # the ATRV-Mini's footprint, 5 cm margin


def cspace(occupied: np.ndarray, resolution: float, radius: float | None = None) -> np.ndarray:
    r = cspace_radius(ROBOT.radius, resolution) if radius is None else radius
    return inflate(occupied, r, resolution)


def worst_clearance(occupied, grid, free, samples):
    """The least footprint clearance (m) over ``samples`` = (cell index, (offset in half cells, its direction), yaw)."""
    cells = np.argwhere(free)
    worst = math.inf
    for k, (r, a), yaw in samples:
        iy, ix = cells[k % len(cells)]
        ox, oy = 0.5 + 0.5 * r * math.cos(a), 0.5 + 0.5 * r * math.sin(a)
        p = ((ix + ox) * grid.resolution, (iy + oy) * grid.resolution)
        worst = min(worst, footprint_clearance(occupied, grid, p, yaw, ROBOT.footprint))
    return worst


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.bool_, (24, 24), elements=st.sampled_from([False] * 12 + [True])),
    st.sampled_from([0.05, 0.1, 0.2, 0.3]),
    st.lists(st.tuples(st.integers(0, 10**6), st.tuples(st.floats(0.0, 1.0), st.floats(-math.pi, math.pi)),
                       st.floats(-math.pi, math.pi)), min_size=1, max_size=20),
)
def test_a_centre_half_a_cell_off_a_free_cell_keeps_the_margin(occupied, resolution, samples):
    grid = GridSpec(occupied.shape, resolution)
    free = ~cspace(occupied, resolution)
    if not free.any():
        return
    assert worst_clearance(occupied, grid, free, samples) >= ROBOT.inflation - 1e-9


def test_without_the_half_cell_term_a_free_cell_breaks_the_margin():
    # The check above fails on the robot's radius alone: a free cell beside a wall, and the robot's centre half a
    # cell off its centre towards the wall.
    resolution = 0.2
    occupied = np.zeros((24, 24), dtype=bool)
    occupied[:, 12] = True
    grid = GridSpec(occupied.shape, resolution)
    free = ~cspace(occupied, resolution, radius=ROBOT.radius)
    corner_first = -math.atan2(ROBOT.footprint[1], ROBOT.footprint[0])  # a footprint corner points along +x
    corners = [(k, (1.0, 0.0), corner_first) for k in range(int(free.sum()))]
    assert worst_clearance(occupied, grid, free, corners) < ROBOT.inflation - 0.02


@pytest.mark.parametrize("resolution", [0.05, 0.1, 0.2])
def test_a_door_of_1_4_m_stays_passable(resolution):
    n = round(6.0 / resolution)
    occupied = np.zeros((n, n), dtype=bool)
    wall, low, high = n // 2, round(2.2 / resolution), round(3.6 / resolution)  # a door from y = 2.2 to 3.6 m
    occupied[:low, wall] = occupied[high:, wall] = True
    free = ~cspace(occupied, resolution)
    left = (wall - round(1.0 / resolution), n // 2)
    right = (wall + round(1.0 / resolution), n // 2)
    assert component_of(free, left)[right[1], right[0]]
    # 0.9 m is not: the robot turning in place needs 0.93 m.
    occupied[low:low + round(0.5 / resolution), wall] = True
    assert not component_of(~cspace(occupied, resolution), left)[right[1], right[0]]


def test_the_shipped_two_rooms_door_is_open():
    scene = load_scene("two_rooms")
    free = ~scene.cspace_mask()
    grid = scene.grid
    a, b = grid.world_to_cell(scene.robot.start), grid.world_to_cell(scene.subject.waypoints[-1])
    assert component_of(free, a)[b[1], b[0]]
