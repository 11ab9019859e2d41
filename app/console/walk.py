"""Re-routing the simulated person's walk around operator edits, so an edited map can always be saved.

The scene loader refuses a walk (``subject.waypoints_m``) with a waypoint inside an obstacle or a leg that crosses
one, which is right for a file written by hand. A map edit the running world accepted must still save, so the
console re-routes the walk on the edited map and tells the operator: a waypoint inside an obstacle moves to the
nearest free cell's centre, and a blocked leg is replaced by the shortest 4-connected path through free cell
centres. Legs between 4-neighbouring cell centres stay inside those two cells, so the loader's sampled check
accepts every new leg. Coordinates are world metres; ``occupied`` is bool (ny, nx), indexed ``[iy, ix]``.
"""

from __future__ import annotations

import itertools
import math
from collections import deque

import numpy as np

from core.errors import SceneError
from core.grid import GridSpec

Point = tuple[float, float]
Cell = tuple[int, int]


def leg_blocked(grid: GridSpec, occupied: np.ndarray, a: Point, b: Point) -> bool:
    """Whether the straight leg a -> b touches an occupied cell, sampled as the scene loader samples it."""
    step = grid.resolution / 8.0
    n = max(2, int(math.ceil(math.dist(a, b) / step)) + 1)
    for t in np.linspace(0.0, 1.0, n):
        ix, iy = grid.world_to_cell((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
        if occupied[iy, ix]:
            return True
    return False


def _neighbours(grid: GridSpec, cell: Cell) -> list[Cell]:
    ix, iy = cell
    return [(x, y) for x, y in ((ix + 1, iy), (ix - 1, iy), (ix, iy + 1), (ix, iy - 1)) if grid.contains_cell(x, y)]


def _nearest_free(grid: GridSpec, occupied: np.ndarray, start: Cell) -> Cell | None:
    """The free cell nearest ``start`` in 4-connected steps (``start`` itself when free)."""
    seen, todo = {start}, deque([start])
    while todo:
        cell = todo.popleft()
        if not occupied[cell[1], cell[0]]:
            return cell
        for n in _neighbours(grid, cell):
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return None


def _free_path(grid: GridSpec, occupied: np.ndarray, start: Cell, goal: Cell) -> list[Cell] | None:
    """The shortest 4-connected path of free cells from ``start`` to ``goal`` (both free), or None."""
    previous: dict[Cell, Cell | None] = {start: None}
    todo = deque([start])
    while todo:
        cell = todo.popleft()
        if cell == goal:
            path = [cell]
            while previous[path[-1]] is not None:
                path.append(previous[path[-1]])  # type: ignore[arg-type]
            return path[::-1]
        for n in _neighbours(grid, cell):
            if n not in previous and not occupied[n[1], n[0]]:
                previous[n] = cell
                todo.append(n)
    return None


def _corners(path: list[Cell]) -> list[Cell]:
    """The path's end cells and the cells where it turns (straight runs become one leg)."""
    kept = [path[0]]
    for before, here, after in zip(path, path[1:], path[2:], strict=False):  # triples: the shorter ones end it
        if (here[0] - before[0], here[1] - before[1]) != (after[0] - here[0], after[1] - here[1]):
            kept.append(here)
    if len(path) > 1:
        kept.append(path[-1])
    return kept


def reroute(grid: GridSpec, occupied: np.ndarray, waypoints: tuple[Point, ...]) -> tuple[Point, ...] | None:
    """The walk re-routed around ``occupied``, or None when the walk is already clear.

    Raises SceneError (one line) when a waypoint has no free cell or two waypoints are in separate free regions.
    """

    def centre(cell: Cell) -> Point:
        c = grid.cell_center(*cell)
        return (float(c[0]), float(c[1]))

    points: list[Point] = []
    for i, p in enumerate(waypoints):
        cell = grid.world_to_cell(p)
        free = _nearest_free(grid, occupied, cell)
        if free is None:
            raise SceneError(f"subject.waypoints_m[{i}]: no free cell left for the walk")
        points.append(p if free == cell else centre(free))
    route: list[Point] = [points[0]]
    for i, (a, b) in enumerate(itertools.pairwise(points)):
        if leg_blocked(grid, occupied, a, b):
            path = _free_path(grid, occupied, grid.world_to_cell(a), grid.world_to_cell(b))
            if path is None:
                raise SceneError(f"subject.waypoints_m[{i}]: the edits cut the walk to waypoints_m[{i + 1}] off")
            route.extend(centre(c) for c in _corners(path))
        route.append(b)
    deduplicated = [route[0]] + [q for p, q in itertools.pairwise(route) if q != p]
    walk = tuple(deduplicated)
    return None if walk == tuple(waypoints) else walk
