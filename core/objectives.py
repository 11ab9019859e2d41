"""Boundary conditions of the control objectives (Sections 5, 6.1 and 7) as int8 label maps.

Every objective is obstacle avoiding: configuration-space obstacles are OBSTACLE in all of them. Obstacles come in
three kinds: *hard* (walls and furniture in configuration space, the person's own keep-out disc), *soft* (what a task
constraint adds: invisible cells, the singular band, the clearance disc) and *fixed* (cells outside a dominant
objective's goal set, for the subject-to mapping). The kinds differ only in how a robot caught inside one is
released (see ``_obstacles_around_robot``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from core.grid import FREE, GOAL, LABEL_DTYPE, OBSTACLE, GridSpec

#: The objectives (Sections 5 and 6): the names the planner, its caches and the displays key them by.
ObjectiveName = Literal["visibility", "precision"]


@dataclass(frozen=True, slots=True)
class Objective:
    """One objective's boundary conditions: ``labels`` int8 (ny, nx) with FREE / OBSTACLE / GOAL."""

    name: ObjectiveName
    labels: np.ndarray

    @property
    def goals(self) -> np.ndarray:
        """bool (ny, nx): the goal cells."""
        goals: np.ndarray = self.labels == GOAL
        return goals

    @property
    def obstacles(self) -> np.ndarray:
        """bool (ny, nx): the obstacle cells."""
        obstacles: np.ndarray = self.labels == OBSTACLE
        return obstacles


def distances_from(grid: GridSpec, center: tuple[float, float] | np.ndarray) -> np.ndarray:
    """float64 (ny, nx): distance (m) from every cell centre to ``center`` (world m)."""
    xs, ys = grid.cell_center_axes()
    distances: np.ndarray = np.hypot(xs - center[0], ys - center[1])
    return distances


def disc_mask(grid: GridSpec, center: tuple[float, float] | np.ndarray, radius: float) -> np.ndarray:
    """bool (ny, nx): cells whose centre lies within ``radius`` (m) of ``center`` (world m)."""
    inside: np.ndarray = distances_from(grid, center) < radius
    return inside


def line_band_mask(
    grid: GridSpec, a: tuple[float, float] | np.ndarray, b: tuple[float, float] | np.ndarray, half_width: float
) -> np.ndarray:
    """bool (ny, nx): cells whose centre lies within ``half_width`` (m) of the infinite line through ``a`` and ``b``.

    The width is raised to at least half a cell diagonal, so the band has no diagonal gaps a path could slip through.
    """
    xs, ys = grid.cell_center_axes()
    dx, dy = b[0] - a[0], b[1] - a[1]
    norm = math.hypot(dx, dy)
    if norm == 0.0:
        return np.zeros(grid.shape, dtype=bool)
    dist = np.abs((xs - a[0]) * dy - (ys - a[1]) * dx) / norm
    band: np.ndarray = dist <= max(half_width, grid.resolution * math.sqrt(0.5))
    return band


def distance_to(mask: np.ndarray, resolution: float) -> np.ndarray:
    """float32 (ny, nx): Euclidean distance (m) from each cell centre to the nearest cell where ``mask`` is True."""
    if not mask.any():
        return np.full(mask.shape, np.inf, dtype=np.float32)
    src = np.where(mask, 0, 255).astype(np.uint8)
    distances: np.ndarray = cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * np.float32(resolution)
    return distances


def _inside(mask: np.ndarray, cell: tuple[int, int]) -> bool:
    """Whether ``cell = (ix, iy)`` indexes ``mask`` (ny, nx) without wrapping around."""
    return bool(0 <= cell[1] < mask.shape[0] and 0 <= cell[0] < mask.shape[1])


def _obstacles_around_robot(
    hard: np.ndarray, soft: np.ndarray, fixed: np.ndarray, robot_cell: tuple[int, int] | None
) -> np.ndarray:
    """bool (ny, nx): the obstacle cells of an objective once the robot at ``robot_cell = (ix, iy)`` is released.

    ``fixed`` obstacles (outside a dominant objective's goal set) always stay. If the robot stands in a ``soft``
    obstacle (the target moved, so it is now in shadow, on the singular line or inside the clearance disc), that
    whole soft region becomes free, or the robot would sit at phi = 1 with no gradient to follow. If it stands in a
    ``hard`` one (configuration space, the person's disc), its own cell and a way out to the nearest cell outside
    it are freed (``way_out``), so it can back out.
    """
    blocked: np.ndarray = hard | soft | fixed
    if robot_cell is None:
        return blocked
    ix, iy = robot_cell
    if not _inside(blocked, robot_cell) or fixed[iy, ix]:
        return blocked
    outside = robot_cell
    if hard[iy, ix]:
        path, outside = way_out(hard, robot_cell)
        blocked = blocked & ~path
    ox, oy = outside
    if soft[oy, ox] and not fixed[oy, ox]:
        blocked = blocked & ~component_of(soft & ~hard & ~fixed, outside)
    blocked[iy, ix] = False
    return blocked


_FOUR = ((1, 0), (-1, 0), (0, 1), (0, -1))


def way_out(hard: np.ndarray, cell: tuple[int, int]) -> tuple[np.ndarray, tuple[int, int]]:
    """The cells of ``hard`` (bool (ny, nx)) on a way from ``cell = (ix, iy)`` (inside ``hard``) to the nearest cell
    outside it, in 4-connected steps that each come nearer (Euclidean) to that outside, and that first cell outside
    (``cell`` itself when there is no way out). A soft region the way comes out in is released like one the robot
    stands in.

    A robot deeper than one cell inside configuration space (an obstacle was put beside it) would otherwise have its
    own cell freed with every neighbour still blocked: no field to follow, and it held still for good. Each step
    goes to a neighbour nearer the outside, so the way never turns towards the obstacle that made the region.
    """
    out = np.zeros(hard.shape, dtype=bool)
    if not _inside(hard, cell) or not hard[cell[1], cell[0]] or hard.all():
        return out, cell
    depth = cv2.distanceTransform(hard.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    ix, iy = cell
    ny, nx = hard.shape
    for _ in range(hard.size):
        if depth[iy, ix] <= 0.0:
            return out, (ix, iy)
        out[iy, ix] = True
        steps = [(ix + dx, iy + dy) for dx, dy in _FOUR if 0 <= ix + dx < nx and 0 <= iy + dy < ny]
        jx, jy = min(steps, key=lambda c: float(depth[c[1], c[0]]))
        if depth[jy, jx] >= depth[iy, ix]:
            break
        ix, iy = jx, jy
    return out, cell


@dataclass(frozen=True, slots=True)
class VisibilityConstraints:
    """What phi_v's boundary conditions are made of before a dominant objective or the robot's release is applied.

    bool (ny, nx) each: ``hard`` (configuration space and the person's keep-out disc), ``soft`` (free cells that do
    not see the target, and while crossing the singular line the band near the person: see :class:`SideChoice`),
    ``goal_cells`` (visible cells clear of every invisible one by the margin, on the chosen side). Built once per
    plan, it serves both phi_v and phi_v|p.
    """

    hard: np.ndarray
    soft: np.ndarray
    goal_cells: np.ndarray


#: Slack (m) on the margin comparison: float32 distances are exact to about 1e-7 of the map's size.
_MARGIN_SLACK = 1e-6


def visibility_constraints(
    cspace: np.ndarray,
    visible: np.ndarray,
    keepout: np.ndarray,
    margin: float,
    resolution: float,
    side: SideChoice | None = None,
) -> VisibilityConstraints:
    """The parts of phi_v's boundary conditions (Section 5) that every use shares; arguments as in
    ``visibility_objective``."""
    hard = cspace | keepout
    invisible = ~visible & ~hard
    # The margin is measured to the shadow's boundary, half a cell before the nearest invisible cell's centre, so a
    # one-cell margin excludes the cells next to shadow (measured centre to centre it excluded nothing: 0.30000001 m
    # in float32 passes a 0.3 m margin). The slack absorbs the float32 distance transform.
    clear_of_shadow = distance_to(invisible, resolution) - np.float32(0.5 * resolution) >= margin - _MARGIN_SLACK
    constraints = VisibilityConstraints(hard, invisible, visible & clear_of_shadow)
    return constraints if side is None else visibility_on_side(constraints, side)


def visibility_on_side(constraints: VisibilityConstraints, side: SideChoice) -> VisibilityConstraints:
    """``constraints`` (built without a side) with the goals kept to ``side``'s chosen side; while it crosses, the
    band near the person is a soft obstacle too (visibility has no band of its own, and would cut across there)."""
    hard = constraints.hard
    near = side.band & ~hard if side.crossing else np.zeros_like(hard)
    return VisibilityConstraints(hard, constraints.soft | near, constraints.goal_cells & side.goal_side & ~near)


def visibility_labels(
    constraints: VisibilityConstraints,
    allowed: np.ndarray | None = None,
    robot_cell: tuple[int, int] | None = None,
) -> Objective:
    """phi_v's label map from its ``constraints``, within ``allowed`` and with the robot released (see below)."""
    fixed = np.zeros_like(constraints.hard) if allowed is None else ~allowed
    blocked = _obstacles_around_robot(constraints.hard, constraints.soft, fixed, robot_cell)
    labels = np.where(blocked, OBSTACLE, FREE).astype(LABEL_DTYPE)
    labels[constraints.goal_cells & ~blocked] = GOAL
    return Objective("visibility", labels)


def visibility_objective(
    cspace: np.ndarray,
    visible: np.ndarray,
    keepout: np.ndarray,
    margin: float,
    resolution: float,
    allowed: np.ndarray | None = None,
    robot_cell: tuple[int, int] | None = None,
    side: SideChoice | None = None,
) -> Objective:
    """phi_v's boundary conditions (Section 5).

    ``cspace``, ``visible``, ``keepout`` (the person's disc), ``allowed``: bool (ny, nx). Obstacles: configuration
    space, the keep-out disc, invisible cells, and cells outside ``allowed`` (a dominant objective's goal set). Goals:
    visible free cells at least ``margin`` (m) from every invisible free cell, so the robot has room to keep up with
    the target before it loses sight. The rest is free. See ``_obstacles_around_robot`` for ``robot_cell``. With a
    ``side`` (:func:`choose_side`), the goals are those on its chosen side, and while it crosses the band near the
    person is an obstacle too.
    """
    constraints = visibility_constraints(cspace, visible, keepout, margin, resolution, side)
    return visibility_labels(constraints, allowed, robot_cell)


@dataclass(frozen=True, slots=True)
class PrecisionConstraints:
    """What phi_p's boundary conditions are made of before a dominant objective or the robot's release is applied.

    ``hard``, ``soft`` (the singular band, the clearance disc and cells without a fix): bool (ny, nx). ``kappa``:
    float64 (ny, nx). ``goal_side`` (bool (ny, nx) or None: anywhere): where goals may lie. Built once per plan, it
    serves both phi_p and phi_p|v.
    """

    hard: np.ndarray
    soft: np.ndarray
    kappa: np.ndarray
    n_goals: int
    goal_side: np.ndarray | None = None


def precision_constraints(
    kappa: np.ndarray,
    kappa_valid: np.ndarray,
    cspace: np.ndarray,
    keepout: np.ndarray,
    band: np.ndarray,
    clearance_disc: np.ndarray,
    n_goals: int,
    side: SideChoice | None = None,
) -> PrecisionConstraints:
    """The parts of phi_p's boundary conditions (Section 6.1) that every use shares; arguments as in
    ``precision_objective``."""
    hard = cspace | keepout
    if side is None:
        soft = (band | clearance_disc | ~kappa_valid) & ~hard
        return PrecisionConstraints(hard, soft, kappa, n_goals)
    soft = (side.band | clearance_disc | ~kappa_valid) & ~hard
    return PrecisionConstraints(hard, soft, kappa, n_goals, side.goal_side)


def lowest(values: np.ndarray, eligible: np.ndarray, n: int) -> np.ndarray:
    """Flat indices of the ``n`` eligible cells of lowest value, ties broken by lower index (as a stable sort would).

    ``values``: float (ny, nx), no NaN; ``eligible``: bool (ny, nx). Fewer if fewer are eligible. Linear time: the
    n-th lowest value is found by partition, and only cells equal to it need the index order.
    """
    cells = np.flatnonzero(eligible)
    if n <= 0:
        return cells[:0]
    if cells.size <= n:
        return cells
    vals = values.ravel()[cells]
    nth = np.partition(vals, n - 1)[n - 1]
    below = cells[vals < nth]
    return np.concatenate([below, cells[vals == nth][: n - below.size]])


def precision_labels(
    constraints: PrecisionConstraints,
    allowed: np.ndarray | None = None,
    robot_cell: tuple[int, int] | None = None,
) -> Objective:
    """phi_p's label map from its ``constraints``, within ``allowed`` and with the robot released (see below)."""
    hard, soft = constraints.hard, constraints.soft
    fixed = np.zeros_like(hard) if allowed is None else ~allowed
    blocked = _obstacles_around_robot(hard, soft, fixed, robot_cell)
    labels = np.where(blocked, OBSTACLE, FREE).astype(LABEL_DTYPE)
    # Released cells stay out of the goal set: they are where the task says the robot should not be.
    candidates = ~(hard | soft | fixed)
    if constraints.goal_side is not None:
        candidates &= constraints.goal_side
    if robot_cell is not None and _inside(blocked, robot_cell) and not blocked[robot_cell[1], robot_cell[0]]:
        candidates &= component_of(~blocked, robot_cell)
    labels.ravel()[lowest(constraints.kappa, candidates, constraints.n_goals)] = GOAL
    return Objective("precision", labels)


def precision_objective(
    kappa: np.ndarray,
    kappa_valid: np.ndarray,
    cspace: np.ndarray,
    keepout: np.ndarray,
    band: np.ndarray,
    clearance_disc: np.ndarray,
    n_goals: int,
    allowed: np.ndarray | None = None,
    robot_cell: tuple[int, int] | None = None,
    side: SideChoice | None = None,
) -> Objective:
    """phi_p's boundary conditions (Section 6.1).

    Obstacles: configuration space, the person's keep-out disc, the singular ``band``, the ``clearance_disc`` around
    the target, and cells outside ``allowed``. Goals: the ``n_goals`` cells of lowest kappa among the remaining
    cells connected to the robot (without that the goals could sit beyond the singular band, where no path leads;
    a robot outside ``allowed``, in a blocked cell or outside the map picks among all allowed cells). Ties break by
    cell index, so the choice is deterministic. With a ``side`` (:func:`choose_side`) its band replaces ``band`` (a
    crossing opens the band far from the person) and the goals are those on its chosen side.
    """
    constraints = precision_constraints(kappa, kappa_valid, cspace, keepout, band, clearance_disc, n_goals, side)
    return precision_labels(constraints, allowed, robot_cell)


def component_of(passable: np.ndarray, cell: tuple[int, int]) -> np.ndarray:
    """bool (ny, nx): the 4-connected component of ``passable`` containing ``cell = (ix, iy)`` (empty if blocked)."""
    ix, iy = cell
    if not _inside(passable, cell) or not passable[iy, ix]:
        return np.zeros(passable.shape, dtype=bool)
    _, comp = cv2.connectedComponents(passable.astype(np.uint8), connectivity=4)
    component: np.ndarray = comp == comp[iy, ix]
    return component


#: The robot crosses the singular line only when the best kappa it can reach on the far side is lower than the best
#: on its own side by at least this factor (issue 10, item 7). The two sides are mirror images in kappa, so a
#: difference comes from obstacles and shadows only, and a small one is not worth driving through the band for: a
#: fix weakens while the robot is in it. After crossing, the side it left must win by the same factor to bring it
#: back, so the choice cannot flip back and forth between two nearly equal sides.
SIDE_FACTOR = 1.5
#: The band is crossed only this far (m) or more beyond the clearance disc around the person: far from the person,
#: where the robot neither passes close to them nor spends long near the singular line's steepest part of kappa.
CROSSING_CLEARANCE = 1.0


@dataclass(frozen=True, slots=True, eq=False)
class SideChoice:
    """Which side of the singular line the objectives' goals lie on (issue 10, item 7, "choose the better side").

    The singular line runs through the stationary camera and the target; kappa is mirror-symmetric about it, so the
    sides differ only by obstacles and visibility. ``goal_side`` (bool (ny, nx)): the half-plane every objective's
    goals are kept to, less the band: the robot's own unless ``crossing``, or every cell when neither side has a
    cell to compare.
    ``band`` (bool (ny, nx)): the band's cells that are obstacles: all of it, or while crossing those within
    ``clearance + CROSSING_CLEARANCE`` of the target, so the way across is far from the person. ``best``: the lowest
    kappa (m²/rad²) among the scored cells the robot can reach (own side, far side), inf where there is none.
    """

    goal_side: np.ndarray
    band: np.ndarray
    crossing: bool
    best: tuple[float, float]


def line_side(grid: GridSpec, a: tuple[float, float], b: tuple[float, float]) -> np.ndarray:
    """bool (ny, nx): the cells whose centre lies left of (or on) the directed line from ``a`` to ``b`` (world m)."""
    xs, ys = grid.cell_center_axes()
    left: np.ndarray = (b[0] - a[0]) * (ys - a[1]) - (b[1] - a[1]) * (xs - a[0]) >= 0.0
    return left


def choose_side(
    grid: GridSpec,
    camera: tuple[float, float],
    target: tuple[float, float],
    robot_cell: tuple[int, int],
    kappa: np.ndarray,
    scored: np.ndarray,
    passable: np.ndarray,
    band: np.ndarray,
    clearance: float,
) -> SideChoice:
    """Choose the side of the singular line through ``camera`` and ``target`` (world m) for the robot in
    ``robot_cell = (ix, iy)``.

    ``kappa`` (float64 (ny, nx)) is compared over the ``scored`` cells (bool: where the ordering's objectives can all
    hold, e.g. precision admits the cell and it is a visibility goal) that the robot reaches through ``passable``
    cells (bool: outside configuration space and the keep-out disc) without entering the ``band`` (bool) within
    ``clearance + CROSSING_CLEARANCE`` (m) of the target. The far side is chosen when its best is lower than the own
    side's by ``SIDE_FACTOR`` (or the own side has none).
    """
    left = line_side(grid, camera, target)
    near = band & (distances_from(grid, target) < clearance + CROSSING_CLEARANCE)
    through = passable & ~near
    inside = _inside(through, robot_cell)
    if inside:
        through = through.copy()
        through[robot_cell[1], robot_cell[0]] = True
    reach = component_of(through, robot_cell) if inside else np.zeros_like(through)
    own_left = bool(left[robot_cell[1], robot_cell[0]]) if inside else True
    own = left if own_left else ~left

    def best(cells: np.ndarray) -> float:
        values = kappa[cells & scored & reach]
        return float(values.min()) if values.size else math.inf

    own_best, far_best = best(own), best(~own)
    if math.isinf(own_best) and math.isinf(far_best):
        return SideChoice(np.ones_like(own), band, False, (own_best, far_best))
    crossing = far_best * SIDE_FACTOR < own_best
    # No goal in the band either side: there the fix is singular, and a robot that stopped in the band it crossed
    # (a visibility goal there) held on the line with its estimate sliding along the ray.
    chosen = (~own if crossing else own) & ~band
    return SideChoice(chosen, near if crossing else band, crossing, (own_best, far_best))
