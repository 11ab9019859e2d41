"""What to plan for this cycle: the tracked estimate, the part of the stationary ray hidden from the robot, or nothing.

The planner plans for one target point. Which point is right depends on who sees the person:

* both cameras: the filter's estimate (:class:`Aim.ESTIMATE`);
* only the stationary camera: the person is on its ray, in the free, in-room part before the first obstacle, and
  (since the robot camera has lost them) most likely where the robot cannot see. Planning for the last fix would be
  planning for a point the robot already sees, so the planner reports "converged" and the robot never moves again.
  Instead the target is the point of that hidden part nearest the filter's estimate (:class:`Aim.RAY`), so the robot
  drives to where it will see them. If the robot sees the whole ray segment, the estimate is used;
* only the mobile camera: the filter's prediction, for as long as the filter's horizon allows;
* neither, or an estimate older than the horizon: nothing (:class:`Aim.SEARCHING`): the robot holds and the vision
  stage searches. A "converged" on a stale fix is never reported, because nothing is planned for it.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from core.grid import GridSpec
from core.messages import Bearing, TargetEstimate, TargetState
from core.visibility import line_of_sight


class Aim(enum.Enum):
    """What the plan is made for."""

    ESTIMATE = "estimate"
    RAY = "stationary ray"
    SEARCHING = "searching"


@dataclass(frozen=True, slots=True)
class PlanTarget:
    """This cycle's planning target: ``target`` (world m, None while SEARCHING) and one line saying why."""

    aim: Aim
    target: tuple[float, float] | None
    reason: str


def ray_segment(grid: GridSpec, occupied: np.ndarray, origin: tuple[float, float], bearing: float) -> np.ndarray:
    """Points (world m, (n, 2)) every half cell along the ray from ``origin`` at world ``bearing`` (rad), from the
    origin up to the first obstacle cell of ``occupied`` (bool (ny, nx)) or the edge of the room.

    A camera that sees the person sees them before the first obstacle on its ray, so that is where they can be.
    """
    step = 0.5 * grid.resolution
    xmin, xmax, ymin, ymax = grid.extent
    reach = math.hypot(xmax - xmin, ymax - ymin)
    t = np.arange(step, reach, step)
    points = np.column_stack([origin[0] + t * math.cos(bearing), origin[1] + t * math.sin(bearing)])
    cells = grid.world_to_cells(points)
    ix, iy = cells[:, 0], cells[:, 1]
    inside = (ix >= 0) & (ix < grid.nx) & (iy >= 0) & (iy < grid.ny)
    passable = inside & ~occupied[np.clip(iy, 0, grid.ny - 1), np.clip(ix, 0, grid.nx - 1)]
    # The segment ends at the first blocked point (obstacle or wall); the origin's own cell may be anything.
    blocked = np.flatnonzero(~passable)
    end = blocked[0] if blocked.size else len(points)
    return points[:end]


def hidden_ray_target(
    grid: GridSpec,
    occupied: np.ndarray,
    stationary: Bearing,
    robot_xy: tuple[float, float],
    prior: tuple[float, float] | None,
) -> tuple[float, float] | None:
    """The point of the stationary ray's free segment hidden from the robot that is nearest ``prior`` (world m;
    without one, the middle of the hidden points), or None when the robot sees the whole segment.

    A point is hidden when the segment from ``robot_xy`` (world m) to it is blocked, or the segment from it to the
    centre of the robot's cell is: the planner judges visibility at cell centres, and a point that the robot's cell
    "sees" while the robot itself does not would have it report converged without seeing anyone.
    """
    cell_centre = tuple(grid.cell_center(*grid.world_to_cell(robot_xy)))
    points = [(float(x), float(y)) for x, y in ray_segment(grid, occupied, stationary.origin, stationary.bearing)]
    hidden = [p for p in points
              if not (line_of_sight(occupied, grid, robot_xy, p) and line_of_sight(occupied, grid, p, cell_centre))]
    if not hidden:
        return None
    if prior is None:
        return hidden[len(hidden) // 2]
    return min(hidden, key=lambda p: math.dist(p, prior))


def plan_target(
    grid: GridSpec,
    occupied: np.ndarray,
    estimate: TargetEstimate,
    stationary: Bearing | None,
    mobile: Bearing | None,
    robot_xy: tuple[float, float],
    horizon: float,
) -> PlanTarget:
    """Choose this cycle's planning target (see the module docstring) at ``estimate.stamp``.

    ``occupied`` is the map (bool (ny, nx)), ``robot_xy`` the robot's position (world m), ``horizon`` (s) how old the
    filter's last fix may be for its estimate to be planned for.
    """
    if stationary is None and mobile is None:
        return PlanTarget(Aim.SEARCHING, None, "SEARCHING: neither camera sees the target")
    if mobile is None:
        assert stationary is not None
        point = hidden_ray_target(grid, occupied, stationary, robot_xy, estimate.position)
        if point is not None:
            return PlanTarget(Aim.RAY, point, "only the stationary camera sees the target: looking along its ray")
    fresh = estimate.fix_age(estimate.stamp) <= horizon and estimate.state is not TargetState.LOST
    if estimate.position is not None and fresh:
        return PlanTarget(Aim.ESTIMATE, estimate.position, "")
    return PlanTarget(Aim.SEARCHING, None, f"SEARCHING: no fix within {horizon:g} s")
