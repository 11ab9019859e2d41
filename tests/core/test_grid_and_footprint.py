"""Grid geometry, configuration-space inflation and footprint clearance against brute-force references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from core.footprint import footprint_clearance, footprint_collides, footprint_corners
from core.grid import GridSpec, inflate


def test_world_cell_round_trip():
    g = GridSpec(shape=(8, 10), resolution=0.25, origin=(-1.0, 2.0))
    for ix in range(10):
        for iy in range(8):
            assert g.world_to_cell(g.cell_center(ix, iy)) == (ix, iy)
    assert g.world_to_cell((-1.0, 2.0)) == (0, 0)
    assert g.world_to_cell((-1.0 + 0.25, 2.0)) == (1, 0)  # cells are half-open
    assert g.extent == (-1.0, 1.5, 2.0, 4.0)
    assert not g.contains_point((1.5, 3.0)) and g.contains_point((1.49, 3.99))


@pytest.mark.parametrize("far", [1e307, -1e307, 1.7e308])
def test_a_point_too_far_for_a_cell_index_is_outside_every_grid(far):
    # (far - origin) / resolution overflows to inf; the cell is clamped, not an OverflowError in the planner.
    g = GridSpec(shape=(8, 10), resolution=0.1, origin=(-1.0, 2.0))
    ix, iy = g.world_to_cell((0.0, far))
    assert ix == 10 and abs(iy) > 10**12 and not g.contains_cell(ix, iy)
    assert not g.contains_cell(*g.world_to_cell((far, 3.0)))


def point_to_square_distance(p, ix, iy, res):
    dx = max(ix * res - p[0], 0.0, p[0] - (ix + 1) * res)
    dy = max(iy * res - p[1], 0.0, p[1] - (iy + 1) * res)
    return math.hypot(dx, dy)


@given(
    arrays(np.bool_, (9, 11), elements=st.sampled_from([False, False, False, False, True])),
    st.floats(0.05, 0.9),
)
@settings(max_examples=40, deadline=None)
def test_inflate_marks_exactly_the_cells_within_radius(mask, radius):
    res = 0.2
    g = GridSpec(shape=mask.shape, resolution=res)
    got = inflate(mask, radius, res)
    for iy in range(mask.shape[0]):
        for ix in range(mask.shape[1]):
            c = g.cell_center(ix, iy)
            border = min(c[0], c[1], g.extent[1] - c[0], g.extent[3] - c[1])
            cells = zip(*np.nonzero(mask), strict=True)
            d = min([border] + [point_to_square_distance(c, jx, jy, res) for jy, jx in cells])
            if abs(d - radius) > 1e-9:
                assert got[iy, ix] == (d < radius), (ix, iy, d)


def test_footprint_corners_rotate_about_the_centre():
    corners = footprint_corners((1.0, 2.0), math.pi / 2, (0.6, 0.4))
    assert np.allclose(corners.mean(0), (1.0, 2.0))
    assert np.allclose(np.ptp(corners, axis=0), (0.4, 0.6))


def sampled_clearance(occupied, g, center, yaw, fp, n=40):
    """Brute force: the minimum distance between points sampled on the footprint's boundary and obstacle squares."""
    corners = footprint_corners(center, yaw, fp)
    best = math.inf
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        for t in np.linspace(0, 1, n):
            p = a + t * (b - a)
            border = min(p[0] - g.extent[0], g.extent[1] - p[0], p[1] - g.extent[2], g.extent[3] - p[1])
            best = min(best, border)
            for jy, jx in zip(*np.nonzero(occupied), strict=True):
                best = min(best, point_to_square_distance(p, jx, jy, g.resolution))
    return max(best, 0.0)


@pytest.mark.parametrize("seed", range(6))
def test_footprint_clearance_against_sampling(seed):
    rng = np.random.default_rng(seed)
    g = GridSpec(shape=(12, 12), resolution=0.25)
    occupied = rng.random((12, 12)) < 0.08
    center = rng.uniform(0.8, 2.2, 2)
    yaw = rng.uniform(-math.pi, math.pi)
    fp = (0.63, 0.54)
    got = footprint_clearance(occupied, g, center, yaw, fp, search_m=5.0)
    ref = sampled_clearance(occupied, g, center, yaw, fp)
    # Sampling the boundary overestimates by at most the sample spacing times sin of the approach angle.
    assert ref - 0.02 <= got <= ref + 1e-9
    assert footprint_collides(occupied, g, center, yaw, fp) == (got <= 0.0)
