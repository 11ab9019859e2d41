"""Line of sight on an occupancy grid (Section 5): which cells see the target.

Sight lines run between exact world points and are blocked by any obstacle cell they pass through (an exact grid
traversal, Amanatides & Woo 1987). All obstacles are taken to be taller than the cameras.

A whole visibility map traces few sight lines: two angular buffers of the obstacles around the target (the nearest
start and the nearest sure end of an obstacle per direction) decide most cells at once, and only the cells they
leave open, along shadow edges, are traced. The result is the traversal's, cell for cell (``tests/core``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from core.grid import GridSpec


@njit(cache=True, nogil=True)
def _axis(a: float, i: int, d: float) -> tuple[int, float, float]:
    """One axis of the grid walk of a segment from ``a`` (cell units, in cell ``i``) moving ``d`` along it: the cell
    step (+1 or -1), the segment parameter between two crossings of cell boundaries, and the parameter of the first
    crossing (1e300 for both when the segment does not move along this axis)."""
    inf = 1e300
    t_d = abs(1.0 / d) if d != 0.0 else inf
    if d > 0:
        first = (i + 1 - a) * t_d
    elif d < 0:
        first = (a - i) * t_d
    else:
        first = inf
    return (1 if d > 0 else -1), t_d, first


@njit(cache=True, nogil=True)
def _clear(occupied: np.ndarray, ax: float, ay: float, bx: float, by: float) -> bool:
    """True when the segment a-b (continuous cell units) crosses no occupied cell other than its two end cells."""
    ny, nx = occupied.shape
    ix, iy = int(math.floor(ax)), int(math.floor(ay))
    ex, ey = int(math.floor(bx)), int(math.floor(by))
    step_x, t_dx, t_x = _axis(ax, ix, bx - ax)
    step_y, t_dy, t_y = _axis(ay, iy, by - ay)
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


# Angular bins of the occluder buffers per cell of grid half-perimeter (bins over a full turn): then even a cell at
# the far side of the grid spans several bins. More bins leave fewer cells to the exact traversal (a bin straddling
# two occluders decides nothing), at a filling cost that grows with the bin count.
_BINS_PER_CELL = 32
# Safety margins, far above the traversal's accumulated rounding (~1e-13 cell per step): a fast decision is taken
# only when no rounding of either computation could change it; everything closer goes to ``_clear``.
_ANGLE_MARGIN = 1e-9
_DIST2_MARGIN = 1e-6


@njit(cache=True, nogil=True)
def _pseudo_angle(dx: float, dy: float) -> float:
    """A monotone stand-in for atan2 (counter-clockwise from +x) in [0, 4): the "diamond angle", one division."""
    if dy >= 0.0:
        return dy / (dx + dy) if dx >= 0.0 else 1.0 - dx / (dy - dx)
    return 2.0 - dy / (-dx - dy) if dx < 0.0 else 3.0 + dx / (dx - dy)


@njit(cache=True, nogil=True)
def _borders_free(occupied: np.ndarray, ox: int, oy: int) -> bool:
    """Whether cell ``(ox, oy)`` has a free cell among its 8 neighbours inside the grid."""
    ny, nx = occupied.shape
    for jy in range(max(oy - 1, 0), min(oy + 2, ny)):
        for jx in range(max(ox - 1, 0), min(ox + 2, nx)):
            if not occupied[jy, jx]:
                return True
    return False


@njit(cache=True, nogil=True)
def _occluder_bounds(occupied: np.ndarray, px: float, py: float, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Per angular bin around ``p`` (cell units): how near an occluder may start, and how far one surely ends.

    Returns ``(near, far)``, float64 (bins,), squared distances (cell units**2). ``near[b]``: the least squared
    distance from ``p`` to an occupied cell whose angular extent (widened by the margin) overlaps bin ``b``, so a
    segment in bin ``b`` shorter than that meets no obstacle. ``far[b]``: the least squared distance to the far
    corner of an occupied cell whose extent (narrowed by the margin) covers all of bin ``b``, so a segment in bin
    ``b`` longer than that passes through that cell's interior. Bins use :func:`_pseudo_angle`, ``bins / 4`` per
    unit; ``bins`` is a power of two.

    Only occupied cells with a free 8-neighbour are binned (1010 of the office map's 5828). ``near`` stays a bound:
    the first occupied cell a sight line from a free ``p`` enters follows a free cell of the 4-connected traversal,
    and a cell that ``p`` touches neighbours ``p``'s own free cell. ``far`` only gets weaker without the others
    (they lie behind binned cells), so more cells are traced, never decided otherwise.
    """
    ny, nx = occupied.shape
    near = np.full(bins, np.inf)
    far = np.full(bins, np.inf)
    per_unit = bins / 4.0
    for oy in range(ny):
        for ox in range(nx):
            if not occupied[oy, ox] or not _borders_free(occupied, ox, oy):
                continue
            x0, y0 = ox - px, oy - py
            x1, y1 = x0 + 1.0, y0 + 1.0
            cx = min(max(0.0, x0), x1)
            cy = min(max(0.0, y0), y1)
            d_near = cx * cx + cy * cy
            if d_near < 1e-12:
                # p touches this cell: its angular extent is ill-conditioned, so no bin may be called clear.
                near[:] = 0.0
                continue
            d_far = max(x0 * x0, x1 * x1) + max(y0 * y0, y1 * y1)
            a = (_pseudo_angle(x0, y0), _pseudo_angle(x1, y0), _pseudo_angle(x0, y1), _pseudo_angle(x1, y1))
            lo, hi = min(a), max(a)
            if hi - lo > 2.0:
                # The extent straddles angle 0: a square seen from outside spans less than half a turn (2 units).
                lo, hi = 4.0, 0.0
                for ai in a:
                    ai = ai + 4.0 if ai < 2.0 else ai
                    lo, hi = min(lo, ai), max(hi, ai)
            margin = _ANGLE_MARGIN * (1.0 + 1.0 / math.sqrt(d_near))
            for b in range(int(math.floor((lo - margin) * per_unit)), int(math.floor((hi + margin) * per_unit)) + 1):
                k = b & (bins - 1)  # b % bins, also for b < 0
                near[k] = min(near[k], d_near)
            for b in range(int(math.ceil((lo + margin) * per_unit)), int(math.floor((hi - margin) * per_unit))):
                k = b & (bins - 1)  # b % bins, also for b < 0
                far[k] = min(far[k], d_far)
    return near, far


@njit(cache=True, nogil=True)
def _visible_cells(occupied: np.ndarray, px: float, py: float) -> np.ndarray:
    """bool (ny, nx): ``_clear`` from ``p`` (cell units) to every free cell centre, without tracing most of them.

    A cell whose segment stays nearer than every occluder in its angular bin is visible, one whose segment runs
    beyond an occluder covering its whole bin is hidden; both facts hold whatever the rounding (see the margins), so
    the result equals tracing every cell. Only the cells between the two bounds, along shadow edges, are traced.
    """
    ny, nx = occupied.shape
    bins = 1 << int(math.ceil(math.log2(_BINS_PER_CELL * (nx + ny))))  # a power of two: b % bins is a mask
    near, far = _occluder_bounds(occupied, px, py, bins)
    per_unit = bins / 4.0
    out = np.zeros((ny, nx), dtype=np.bool_)
    for iy in range(ny):
        for ix in range(nx):
            if occupied[iy, ix]:
                continue
            dx, dy = ix + 0.5 - px, iy + 0.5 - py
            d2 = dx * dx + dy * dy
            if d2 == 0.0:
                out[iy, ix] = True
                continue
            k = min(int(_pseudo_angle(dx, dy) * per_unit), bins - 1)
            if d2 + _DIST2_MARGIN < near[k]:
                out[iy, ix] = True
            elif d2 <= far[k] + _DIST2_MARGIN:
                out[iy, ix] = _clear(occupied, px, py, ix + 0.5, iy + 0.5)
    return out


def visible_from(occupied: np.ndarray, grid: GridSpec, point: np.ndarray | tuple[float, float]) -> np.ndarray:
    """bool (ny, nx): free cells whose centre has a clear line of sight to ``point`` (world m).

    ``occupied``: bool (ny, nx) physical obstacles (another shape is a ValueError). Obstacle cells are never visible.
    A point outside the map (or not finite) or inside an obstacle sees nothing.
    """
    occ = np.ascontiguousarray(occupied, dtype=np.bool_)
    if occ.shape != grid.shape:
        raise ValueError(f"visible_from: occupied has shape {occ.shape}, the grid {grid.shape}")
    # Both tests: just below the far edge, the point's cell can round to one past the last.
    if not grid.contains_point(point) or not grid.contains_cell(*grid.world_to_cell(point)):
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
    _clear(occ, 0.5, 0.5, 2.5, 2.5)  # line_of_sight calls it from Python, with these types
