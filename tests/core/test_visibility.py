"""Line of sight on the grid against a brute-force sampled reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.grid import GridSpec
from core.visibility import line_of_sight, visible_from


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
                d = g.cell_center(jx, jy) - target
                corner_hits = 0
                for t in np.linspace(0, 1, 2001):
                    u = g.to_grid_units(target + t * d)
                    if np.all(np.abs(u - np.round(u)) < 1e-3):
                        corner_hits += 1
                assert corner_hits > 0, (jx, jy)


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
