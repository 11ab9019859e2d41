"""The planning stage: from a target estimate, the robot's position and the map, to solved objectives (a Plan).

One ``step`` builds the boundary conditions of the objectives the ordering needs, solves each with the harmonic
solver and returns a frozen ``Plan``. It holds no thread and reads no clock; ``now`` is passed in.

What does not change is not computed again, and what the objectives share is computed once:

* per map: the configuration-space obstacles; per map and target: the visibility mask;
* per plan: the distances to the target (both discs), and each objective's constraints (its hard and soft
  obstacles, the shadow's distance transform), which serve the objective on its own and within the dominant one;
* per objective: a label map equal to the previous one's reuses its field (no solve, 0 sweeps); any other is solved
  warm-started from that field, and only on the box that its goals' components span (outside it ``v`` is exactly 0,
  see ``_goal_connected_box``).

Every cache holds the last value only, so the planner's memory does not grow, and the Plan is the same as a fresh
planner's would be (up to the solver's tolerance, through warm starts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from core import harmonic
from core.compose import KappaDescent, SolvedObjective
from core.errors import ViewpointError
from core.geometry import kappa_field
from core.grid import GOAL, OBSTACLE, GridSpec
from core.objectives import (
    Objective,
    ObjectiveName,
    PrecisionConstraints,
    SideChoice,
    VisibilityConstraints,
    choose_side,
    distances_from,
    line_band_mask,
    precision_constraints,
    precision_labels,
    visibility_constraints,
    visibility_labels,
    visibility_on_side,
)
from core.scene import Ordering, PlannerSpec, Scene
from core.visibility import visible_from


class PlannerInputError(ViewpointError, ValueError):
    """A non-finite target or robot position, or a map that does not fit the scene's grid, given to ``step``."""


def finite_xy(name: str, xy: tuple[float, float], caller: str = "Planner.step") -> tuple[float, float]:
    """``xy`` as two finite floats, or a PlannerInputError naming ``caller`` and ``name``."""
    try:
        x, y = float(xy[0]), float(xy[1])
    except (TypeError, ValueError, IndexError, OverflowError):
        raise PlannerInputError(f"{caller}: {name} must be two numbers (x, y) in metres, got {xy!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise PlannerInputError(f"{caller}: {name} must be finite, got ({x}, {y})")
    return x, y


def _finite_points(name: str, points: np.ndarray | None) -> np.ndarray:
    """``points`` as a contiguous float64 (n, 2) array of finite world coordinates (m), or a PlannerInputError."""
    if points is None:
        return np.zeros((0, 2))
    try:
        array = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    except (TypeError, ValueError):
        raise PlannerInputError(f"Planner.step: {name} must be (n, 2) world points in metres") from None
    if array.shape[0] > MAX_REGION_POINTS:
        raise PlannerInputError(f"Planner.step: {name} has {array.shape[0]} points, at most {MAX_REGION_POINTS}")
    if not np.isfinite(array).all():
        raise PlannerInputError(f"Planner.step: {name} must be finite")
    return array


#: Points of a visible region the planner traces at most (one visibility sweep of the map each).
MAX_REGION_POINTS = 64


def region_visibility(
    occupied: np.ndarray, grid: GridSpec, target: tuple[float, float], region: np.ndarray
) -> np.ndarray:
    """bool (ny, nx): the cells that see ``target`` and every point of ``region`` (world m, (n, 2)).

    Region points inside an obstacle cell or off the map are left out: nothing sees them, and the person is not
    there (an obstacle cell is never a place the person can stand).
    """
    visible = visible_from(occupied, grid, target)
    for x, y in region:
        point = (float(x), float(y))
        if not grid.contains_point(point):
            continue
        ix, iy = grid.world_to_cell(point)
        if grid.contains_cell(ix, iy) and not occupied[iy, ix]:
            visible &= visible_from(occupied, grid, point)
    return visible


@dataclass(frozen=True, slots=True)
class Plan:
    """The solved objectives of one planning cycle, and the fields behind them, for the controller and the console.

    ``dominant`` is phi_d, ``subordinate`` phi_s on its own constraints, ``subordinate_within`` phi_s|d (the last two
    are None for a single-objective ordering). Arrays are (ny, nx) on the scene's grid: ``kappa`` float64 with
    ``kappa_valid`` bool, ``visible`` bool (cells that see the target and the visible region), ``cspace`` bool.
    ``target`` is the world position (m) planned for. ``kappa_descent`` is what the final kappa descent inside the
    goal sets needs (``core.compose``). ``side`` is the side of the singular line the goals were kept to
    (``core.objectives.choose_side``; None for a ``core.team`` member planning among several observers).
    """

    stamp: float
    target: tuple[float, float]
    ordering: Ordering
    dominant: SolvedObjective
    subordinate: SolvedObjective | None
    subordinate_within: SolvedObjective | None
    kappa: np.ndarray
    kappa_valid: np.ndarray
    visible: np.ndarray
    cspace: np.ndarray
    sweeps: dict[str, int] = field(default_factory=dict)
    converged: bool = True
    kappa_descent: KappaDescent | None = None
    side: SideChoice | None = None

    @property
    def objectives(self) -> tuple[SolvedObjective, ...]:
        return tuple(o for o in (self.dominant, self.subordinate, self.subordinate_within) if o is not None)


#: Per ordering: the dominant objective, and the one that runs in its null space (None for a single objective).
_NAMES: dict[Ordering, tuple[ObjectiveName, ObjectiveName | None]] = {
    Ordering.PRECISION_SUBJECT_TO_VISIBILITY: ("visibility", "precision"),
    Ordering.VISIBILITY_SUBJECT_TO_PRECISION: ("precision", "visibility"),
    Ordering.VISIBILITY_ONLY: ("visibility", None),
    Ordering.PRECISION_ONLY: ("precision", None),
}


def _names(ordering: Ordering) -> tuple[ObjectiveName, ObjectiveName | None]:
    return _NAMES[ordering]


@dataclass(frozen=True, slots=True)
class _Solved:
    """One objective's last label map (int8 (ny, nx)) and its solution ``v`` (float64 (ny, nx)), for reuse and seeds."""

    labels: np.ndarray
    v: np.ndarray
    converged: bool


def _goal_connected_box(labels: np.ndarray) -> tuple[slice, slice] | None:
    """The smallest box (rows, columns) holding every goal and every free cell 4-connected to one, or None if none.

    Outside it every cell is an obstacle or a free cell with no goal in its component, where ``v`` is exactly 0, and
    none of them neighbours a cell inside that is solved for. Solving the box alone, with its outside as obstacle
    (the solver's border), is therefore the same problem as solving the whole map, on fewer cells.
    """
    passable = (labels != OBSTACLE).view(np.uint8)
    n, component, stats, _ = cv2.connectedComponentsWithStats(passable, connectivity=4)
    with_goal = np.zeros(n, dtype=bool)
    with_goal[component[labels == GOAL]] = True
    if not with_goal.any():
        return None
    box = stats[with_goal]
    x0, y0 = box[:, cv2.CC_STAT_LEFT].min(), box[:, cv2.CC_STAT_TOP].min()
    x1 = (box[:, cv2.CC_STAT_LEFT] + box[:, cv2.CC_STAT_WIDTH]).max()
    y1 = (box[:, cv2.CC_STAT_TOP] + box[:, cv2.CC_STAT_HEIGHT]).max()
    return slice(int(y0), int(y1)), slice(int(x0), int(x1))


@dataclass(frozen=True, slots=True)
class TaskMasks:
    """What one plan's objectives are built from besides the map, on the scene's grid (ny, nx).

    ``keepout``: the person's keep-out disc (bool); ``clearance``: the clearance disc around the target (bool);
    ``band``: the singular band along the stationary camera's line to the target (bool); ``kappa`` (float64) and
    ``kappa_valid`` (bool): the condition number of a fix from each cell and whether there is one.
    """

    keepout: np.ndarray
    clearance: np.ndarray
    band: np.ndarray
    kappa: np.ndarray
    kappa_valid: np.ndarray


def task_masks(
    scene: Scene, settings: PlannerSpec, target: tuple[float, float], robot_cell: tuple[int, int]
) -> TaskMasks:
    """The masks of one plan for ``target`` (world m) with the robot in ``robot_cell = (ix, iy)``; pure."""
    grid = scene.grid
    # The person's keep-out disc shrinks to leave the robot's own cell outside it: when the person walks up to
    # the robot, the robot stays in free space and is pushed away instead of being trapped inside an obstacle.
    robot_center = grid.cell_center(*robot_cell)
    keep_radius = min(scene.subject.radius + scene.robot.radius, math.dist(robot_center, target))
    to_target = distances_from(grid, target)
    kappa, kappa_valid = kappa_field(grid, scene.camera.position, target)
    return TaskMasks(
        keepout=to_target < keep_radius,
        clearance=to_target < settings.clearance,
        band=line_band_mask(grid, scene.camera.position, target, settings.singular_band),
        kappa=kappa,
        kappa_valid=kappa_valid,
    )


def allowed_cells(cspace: np.ndarray, visible: np.ndarray, masks: TaskMasks) -> np.ndarray:
    """bool (ny, nx): the cells that no objective's constraints block, whatever the ordering.

    That is every cell that is neither a hard obstacle (``cspace``, the keep-out disc) nor a soft one of either
    objective (not ``visible``, the clearance disc, the singular band, no fix): the complement of the union of
    ``visibility_constraints`` and ``precision_constraints`` built from the same ``masks``. The run metrics rank the
    robot's cell by kappa among these.
    """
    allowed: np.ndarray = precision_admissible(cspace, masks) & visible
    return allowed


def precision_admissible(cspace: np.ndarray, masks: TaskMasks) -> np.ndarray:
    """bool (ny, nx): the cells precision's constraints do not block (neither ``cspace`` nor the keep-out disc, the
    clearance disc, the singular band or a cell without a fix): where the final kappa descent may go."""
    blocked = cspace | masks.keepout | masks.clearance | masks.band | ~masks.kappa_valid
    admissible: np.ndarray = ~blocked
    return admissible


#: The relative tolerance of the planner's solves (``harmonic.solve``'s ``tol``, 1e-8 by default there), unless
#: ``solver_options`` set one. The controller reads directions from the fields, and an error of ~1e-7 of a cell's own
#: value (the stopping bound runs ~10x above the true error) turns a direction only where the field's relative
#: gradient per cell is that small, i.e. at a saddle. On the office trace of ``viewpoint bench pipeline`` (81 plans)
#: tolerances 1e-8 / 1e-7 / 1e-6 took 40.6 / 35.8 / 31.2 multigrid cycles per plan (CPU p95 48 / 46 / 41 ms), the
#: fields at 1e-6 within 9e-8 decades of those at 1e-8.
PLAN_TOL = 1e-6


class Planner:
    """Builds and solves the objectives for the scene's camera and robot; holds the caches (see the module doc)."""

    def __init__(self, scene: Scene, solver_options: dict[str, Any] | None = None):
        self.scene = scene
        self.grid: GridSpec = scene.grid
        self.solver_options = {"tol": PLAN_TOL, **(solver_options or {})}
        self._solved: dict[str, _Solved] = {}
        self._map_key: bytes | None = None  # the packed map the cached masks were derived from
        self._cspace: np.ndarray | None = None
        self._visible_key: tuple[tuple[float, float], bytes] | None = None
        self._visible: np.ndarray | None = None

    def _map_derived(
        self, occupied: np.ndarray, target: tuple[float, float], region: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(cspace, visible)`` for map ``occupied`` (bool (ny, nx)), ``target`` (world m) and ``region`` (world m,
        (n, 2)), from the cache if none changed: configuration-space obstacles (per map) and the cells that see the
        target and every point of the region (per map, target and region), both bool (ny, nx)."""
        key = np.packbits(occupied).tobytes()
        if key != self._map_key:
            self._map_key = key
            self._cspace = self.scene.cspace_mask(occupied)
            self._visible = None
        assert self._cspace is not None
        visible_key = (target, region.tobytes())
        if self._visible is None or self._visible_key != visible_key:
            visible = region_visibility(occupied, self.grid, target, region)
            if len(region) and not (visible & ~self._cspace).any():
                # No place the robot can stand sees all of the region: plan to see the target at least.
                visible = visible_from(occupied, self.grid, target)
            self._visible = visible
            self._visible_key = visible_key
        return self._cspace, self._visible

    def task_masks(self, settings: PlannerSpec, target: tuple[float, float], robot_cell: tuple[int, int]) -> TaskMasks:
        """This plan's :class:`TaskMasks` (module function ``task_masks`` for the scene); ``core.team`` overrides it
        to take κₙ and the singular band over every other observer."""
        return task_masks(self.scene, settings, target, robot_cell)

    def _kappa_descent(self, target: tuple[float, float], admissible: np.ndarray) -> KappaDescent | None:
        """What the final kappa descent needs, for the scene's stationary camera's kappa; None for a planner whose
        ``task_masks`` is overridden (a ``core.team`` member ranks by kappa over several observers, which this
        descent, on one camera's kappa, would not follow)."""
        if type(self).task_masks is not Planner.task_masks:
            return None
        return KappaDescent(self.scene.camera.position, target, admissible, self.scene.robot.max_accel)

    def _side(
        self,
        target: tuple[float, float],
        robot_cell: tuple[int, int],
        masks: TaskMasks,
        cspace: np.ndarray,
        scored: np.ndarray,
        clearance: float,
    ) -> SideChoice | None:
        """Which side of the singular line to plan on (:func:`core.objectives.choose_side`), comparing kappa over the
        ``scored`` cells (bool (ny, nx)); None for a ``core.team`` member (its ``task_masks`` overridden) among more
        than one other observer, whose kappa has no one singular line."""
        alone = len(self.scene.cameras) == 1 and len(self.scene.robots) == 1
        if type(self).task_masks is not Planner.task_masks and not alone:
            return None
        passable = ~(cspace | masks.keepout)
        return choose_side(self.grid, self.scene.camera.position, target, robot_cell, masks.kappa, scored, passable,
                           masks.band, clearance)

    def _solve(self, key: str, objective: Objective, sweeps: dict[str, int]) -> tuple[SolvedObjective, bool]:
        """Solve ``objective`` as ``key``: reuse the last field if its labels are unchanged, else solve only the box
        the goals reach, seeded with the last field there."""
        labels = objective.labels
        prev = self._solved.get(key)
        if prev is not None and np.array_equal(prev.labels, labels):
            sweeps[key] = 0
            return SolvedObjective(key, labels, prev.v), prev.converged
        v = np.zeros(labels.shape)
        converged = True
        sweeps[key] = 0
        box = _goal_connected_box(labels)
        if box is not None:
            seed = prev.v[box] if prev is not None and prev.v.shape == labels.shape else None
            sol = harmonic.solve(np.ascontiguousarray(labels[box]), init=seed, **self.solver_options)
            v[box] = sol.v
            converged = bool(sol.converged)
            sweeps[key] = int(sol.sweeps)
        v.setflags(write=False)
        self._solved[key] = _Solved(labels, v, converged)
        return SolvedObjective(key, labels, v), converged

    def step(
        self,
        target: tuple[float, float],
        robot_xy: tuple[float, float],
        occupied: np.ndarray,
        settings: PlannerSpec,
        now: float,
        keep_clear: np.ndarray | None = None,
        visible_region: np.ndarray | None = None,
    ) -> Plan:
        """Plan for ``target`` (world m) with the robot at ``robot_xy`` (world m) on map ``occupied`` (bool (ny, nx)).

        ``keep_clear`` (bool (ny, nx), optional): configuration-space cells the robot must not enter besides the
        map's, hard obstacles of every objective (``core.team`` puts the other robots there); they hide nothing.

        ``visible_region`` (world m, (n, 2)) are points the robot must see besides the target: the visibility
        objective's visible cells (``Plan.visible``) are those that see all of them (see :func:`region_visibility`),
        so a robot that sees one edge of the person, or one end of the stretch of the stationary ray where they may
        be, is not at a goal. When no cell outside configuration space sees all of them, the target alone is used.
        None is the target alone; precision is planned for ``target`` either way.

        Non-finite positions or region points and a map of another shape or dtype raise :class:`PlannerInputError`.
        A target or robot outside the map is planned for as it is (nothing sees such a target, no cell releases such
        a robot).
        """
        grid = self.grid
        target = finite_xy("target", target)
        robot_xy = finite_xy("robot_xy", robot_xy)
        for name, mask in (("occupied", occupied), ("keep_clear", keep_clear)):
            array = None if mask is None else np.asarray(mask)
            if array is not None and (array.shape != grid.shape or array.dtype != np.bool_):
                raise PlannerInputError(
                    f"Planner.step: {name} must be bool {grid.shape}, got {array.dtype} {array.shape}"
                )
        occupied = np.asarray(occupied)
        region = _finite_points("visible_region", visible_region)
        cspace, visible = self._map_derived(occupied, target, region)
        robot_cell = grid.world_to_cell(robot_xy)
        masks = self.task_masks(settings, target, robot_cell)
        if keep_clear is not None:
            cspace = cspace | keep_clear
        kappa, kappa_valid = masks.kappa, masks.kappa_valid

        dom_name, sub_name = _names(settings.ordering)
        admissible = precision_admissible(cspace, masks)
        seen = None  # visibility's constraints before the side is chosen, for the orderings that have it
        scored = admissible
        if "visibility" in (dom_name, sub_name):
            seen = visibility_constraints(cspace, visible, masks.keepout, settings.visibility_margin, grid.resolution)
            scored = admissible & seen.goal_cells
        side = self._side(target, robot_cell, masks, cspace, scored, settings.clearance)

        def constraints(name: ObjectiveName) -> VisibilityConstraints | PrecisionConstraints:
            if name == "visibility":
                assert seen is not None
                return seen if side is None else visibility_on_side(seen, side)
            return precision_constraints(
                kappa, kappa_valid, cspace, masks.keepout, masks.band, masks.clearance, settings.precision_goals, side
            )

        # Built once: the objective on its own and within the dominant one differ only in ``allowed``.
        shared = {name: constraints(name) for name in (dom_name, sub_name) if name is not None}

        def build(name: ObjectiveName, allowed: np.ndarray | None) -> Objective:
            built = shared[name]
            if isinstance(built, VisibilityConstraints):
                return visibility_labels(built, allowed, robot_cell)
            return precision_labels(built, allowed, robot_cell)

        sweeps: dict[str, int] = {}
        dominant_obj = build(dom_name, None)
        dominant, ok_d = self._solve(dom_name, dominant_obj, sweeps)
        subordinate = within = None
        ok_s = ok_w = True
        if sub_name is not None:
            subordinate, ok_s = self._solve(sub_name, build(sub_name, None), sweeps)
            within, ok_w = self._solve(f"{sub_name}|{dom_name}", build(sub_name, dominant_obj.goals), sweeps)
        return Plan(
            stamp=now,
            target=target,
            ordering=settings.ordering,
            dominant=dominant,
            subordinate=subordinate,
            subordinate_within=within,
            kappa=kappa,
            kappa_valid=kappa_valid,
            visible=visible,
            cspace=cspace,
            sweeps=sweeps,
            converged=ok_d and ok_s and ok_w,
            kappa_descent=self._kappa_descent(target, admissible),
            side=side,
        )
