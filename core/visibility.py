"""Line of sight on an occupancy grid (Section 5): which cells see the target.

Sight lines run between exact world points and are blocked by any obstacle cell they pass through (an exact grid
traversal, Amanatides & Woo 1987). All obstacles are taken to be taller than the cameras.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from core.grid import GridSpec


@njit(cache=True, nogil=True)
def _clear(occupied: np.ndarray, ax: float, ay: float, bx: float, by: float) -> bool:
    """True when the segment a-b (continuous cell units) crosses no occupied cell other than its two end cells."""
    ny, nx = occupied.shape
    ix, iy = int(math.floor(ax)), int(math.floor(ay))
    ex, ey = int(math.floor(bx)), int(math.floor(by))
    dx, dy = bx - ax, by - ay
    step_x = 1 if dx > 0 else -1
    step_y = 1 if dy > 0 else -1
    inf = 1e300
    t_dx = abs(1.0 / dx) if dx != 0.0 else inf
    t_dy = abs(1.0 / dy) if dy != 0.0 else inf
    if dx > 0:
        t_x = (ix + 1 - ax) * t_dx
    elif dx < 0:
        t_x = (ax - ix) * t_dx
    else:
        t_x = inf
    if dy > 0:
        t_y = (iy + 1 - ay) * t_dy
    elif dy < 0:
        t_y = (ay - iy) * t_dy
    else:
        t_y = inf
    n = abs(ex - ix) + abs(ey - iy)
    for _ in range(n):
        if t_x < t_y:
            ix += step_x
            t_x += t_dx
        else:
            iy += step_y
            t_y += t_dy
        if ix == ex and iy == ey:
            return True
        if ix < 0 or iy < 0 or ix >= nx or iy >= ny or occupied[iy, ix]:
            return False
    return True


@njit(cache=True, nogil=True)
def _visible_cells(occupied: np.ndarray, px: float, py: float) -> np.ndarray:
    ny, nx = occupied.shape
    out = np.zeros((ny, nx), dtype=np.bool_)
    for iy in range(ny):
        for ix in range(nx):
            if not occupied[iy, ix]:
                out[iy, ix] = _clear(occupied, px, py, ix + 0.5, iy + 0.5)
    return out


def visible_from(occupied: np.ndarray, grid: GridSpec, point: np.ndarray | tuple[float, float]) -> np.ndarray:
    """bool (ny, nx): free cells whose centre has a clear line of sight to ``point`` (world m).

    ``occupied``: bool (ny, nx) physical obstacles. Obstacle cells are never visible. A point outside the map or inside
    an obstacle sees nothing.
    """
    occ = np.ascontiguousarray(occupied, dtype=np.bool_)
    if not grid.contains_point(point):
        return np.zeros(grid.shape, dtype=bool)
    ix, iy = grid.world_to_cell(point)
    if occ[iy, ix]:
        return np.zeros(grid.shape, dtype=bool)
    gx, gy = grid.to_grid_units(point)
    return _visible_cells(occ, float(gx), float(gy))


def line_of_sight(
    occupied: np.ndarray, grid: GridSpec, a: np.ndarray | tuple[float, float], b: np.ndarray | tuple[float, float]
) -> bool:
    """True when the segment between world points ``a`` and ``b`` crosses no obstacle cell (ends included)."""
    occ = np.ascontiguousarray(occupied, dtype=np.bool_)
    if not (grid.contains_point(a) and grid.contains_point(b)):
        return False
    (ax, ay), (bx, by) = grid.world_to_cell(a), grid.world_to_cell(b)
    if occ[ay, ax] or occ[by, bx]:
        return False
    ga, gb = grid.to_grid_units(a), grid.to_grid_units(b)
    return bool(_clear(occ, float(ga[0]), float(ga[1]), float(gb[0]), float(gb[1])))


def warmup() -> None:
    """JIT-compile the kernels on a tiny grid so no compilation happens in a control loop."""
    occ = np.zeros((3, 3), dtype=np.bool_)
    occ[1, 1] = True
    _visible_cells(occ, 0.5, 0.5)
