"""What to plan for this cycle: the tracked estimate, the part of the stationary ray hidden from the robot, or nothing.

The planner plans for one target point. Which point is right depends on who sees the person:

* both cameras: the filter's estimate (:class:`Aim.ESTIMATE`);
* only the stationary camera (or the mobile camera's match gave no accepted fix): the person is on its ray, in the
  free, in-room part before the first obstacle, and (since the robot camera has lost them) most likely where the
  robot cannot see. Planning for the last fix would be planning for a point the robot already sees, so the planner
  reports "converged" and the robot never moves again. Instead the target is a point of that hidden part
  (:class:`Aim.RAY`, see :func:`hidden_ray_target`), so the robot drives to where it will see them. If the robot sees
  the whole ray segment, the estimate is used;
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
from core.visibility import line_of_sight, visible_from


class Aim(enum.Enum):
    """What the plan is made for."""

    ESTIMATE = "estimate"
    RAY = "stationary ray"
    SEARCHING = "searching"


@dataclass(frozen=True, slots=True)
class PlanTarget:
    """This cycle's planning target: ``target`` (world m, None while SEARCHING) and one line saying why.

    ``region`` (world m) are the points the robot must see besides the target (``Planner.step``'s
    ``visible_region``): the person's outline around an estimate, or the hidden stretch of the stationary ray.
    """

    aim: Aim
    target: tuple[float, float] | None
    reason: str
    region: tuple[tuple[float, float], ...] = ()


#: Ray points (half a cell apart) that a target keeps from the edge of the robot's view: one cell.
_EDGE_POINTS = 2
#: Candidates checked against the planner's visibility at most (each check is one visibility sweep of the map).
_PLANNER_CHECKS = 8
#: Points of the person's outline the robot must see around an estimate (every 45 degrees).
OUTLINE_POINTS = 8
#: Points of a hidden ray stretch the robot must see at most (evenly spread; each is one visibility sweep).
STRETCH_POINTS = 12
#: The filter's predicted region reaches this many standard deviations (2: 86 % of a 2-D Gaussian).
PREDICTED_SIGMAS = 2.0


def outline(center: tuple[float, float], radius: float) -> tuple[tuple[float, float], ...]:
    """``OUTLINE_POINTS`` world points (m) on the circle of ``radius`` (m) around ``center``: the person's outline.

    Seeing them all, not only the centre, is seeing the person: a robot that sees one edge past an occluder gets a
    bearing biased towards that edge, and a fix that the planner would call visible (``two_rooms_occluder``).
    """
    if radius <= 0.0:
        return ()
    turns = np.arange(OUTLINE_POINTS) * (2.0 * math.pi / OUTLINE_POINTS)
    return tuple((center[0] + radius * math.cos(a), center[1] + radius * math.sin(a)) for a in turns)


def hidden_stretch(
    grid: GridSpec,
    occupied: np.ndarray,
    stationary: Bearing,
    robot_xy: tuple[float, float],
    point: tuple[float, float],
    predicted: tuple[tuple[float, float], float] | None = None,
) -> tuple[tuple[float, float], ...]:
    """The run of the stationary ray's free segment hidden from ``robot_xy`` (world m) that holds ``point`` (a point
    of it, world m), as at most ``STRETCH_POINTS`` evenly spread world points (m), both ends included.

    The person may stand anywhere along it: planning to see all of it, not one point, drives the robot to where it
    sees them wherever they are on it (issue 10, item 3). ``predicted`` = (centre (world m), radius (m)) narrows it
    to the filter's predicted region: the points of the run within that radius of the centre (``point`` is kept).
    """
    points = ray_segment(grid, occupied, stationary.origin, stationary.bearing)
    if len(points) == 0:
        return ()
    hidden = np.array([not line_of_sight(occupied, grid, robot_xy, (float(x), float(y))) for x, y in points])
    at = int(np.argmin(np.hypot(points[:, 0] - point[0], points[:, 1] - point[1])))
    if not hidden[at]:
        return ()
    if predicted is not None:
        (cx, cy), radius = predicted
        hidden &= np.hypot(points[:, 0] - cx, points[:, 1] - cy) <= radius
        hidden[at] = True
    lo, hi = at, at
    while lo > 0 and hidden[lo - 1]:
        lo -= 1
    while hi + 1 < len(points) and hidden[hi + 1]:
        hi += 1
    picks = np.unique(np.linspace(lo, hi, min(STRETCH_POINTS, hi - lo + 1)).round().astype(int))
    return tuple((float(points[i, 0]), float(points[i, 1])) for i in picks)


def predicted_region(estimate: TargetEstimate, person_radius: float) -> tuple[tuple[float, float], float] | None:
    """Where the filter predicts the person: (its mean (world m), the person's radius plus ``PREDICTED_SIGMAS`` times
    the position's largest standard deviation (m)), or None for a LOST estimate (no prediction: anywhere)."""
    if estimate.state is TargetState.LOST or estimate.position is None or estimate.covariance is None:
        return None
    largest = float(np.linalg.eigvalsh(np.asarray(estimate.covariance, dtype=np.float64))[-1])
    if not math.isfinite(largest):
        return None
    return estimate.position, person_radius + PREDICTED_SIGMAS * math.sqrt(max(largest, 0.0))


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
    keep: tuple[float, float] | None = None,
) -> tuple[float, float] | None:
    """The point of the stationary ray's free segment hidden from the robot that is nearest ``prior`` (world m;
    without one, the middle of the hidden points), or None when the robot sees the whole segment.

    ``keep`` (world m), the last cycle's target, stays the target while a hidden point lies within half a cell of it:
    a target that hopped between points as the robot turned would have it turn back and forth. A point is hidden when
    the segment from ``robot_xy`` (world m) to it is blocked and the planner's visibility (``visible_from`` the point,
    judged at cell centres) does not include the robot's cell either: a point that the robot's cell "sees" while the
    robot does not would have the planner report converged with nobody in sight.
    """
    points = [(float(x), float(y)) for x, y in ray_segment(grid, occupied, stationary.origin, stationary.bearing)]
    hidden = np.array([not line_of_sight(occupied, grid, robot_xy, p) for p in points], dtype=bool)
    if not hidden.any():
        return None
    # Keep away from the shadow's edge by one cell (two points), where the two judgements of visibility disagree.
    seen_near = np.convolve((~hidden).astype(int), np.ones(2 * _EDGE_POINTS + 1, dtype=int), mode="same") > 0
    deep = hidden & ~seen_near
    candidates = [p for p, chosen in zip(points, deep if deep.any() else hidden, strict=True) if chosen]
    if keep is not None:
        near = min(candidates, key=lambda p: math.dist(p, keep))
        if math.dist(near, keep) <= 0.5 * grid.resolution:
            candidates.insert(0, near)
    elif prior is not None:
        candidates.sort(key=lambda p: math.dist(p, prior))
    else:
        # The middle taken first: during sort() the list reads as empty, so a key that indexes it raises.
        middle = candidates[len(candidates) // 2]
        candidates.sort(key=lambda p: math.dist(p, middle))
    ix, iy = grid.world_to_cell(robot_xy)
    for p in candidates[:_PLANNER_CHECKS]:
        if not (grid.contains_cell(ix, iy) and visible_from(occupied, grid, p)[iy, ix]):
            return p
    return None


def _on_ray(xy: tuple[float, float], ray: Bearing) -> tuple[float, tuple[float, float]]:
    """The distance (m) from ``xy`` (world m) to the half-line of ``ray`` (inf behind its origin), and the point of
    the ray nearest it (world m): the point of the ray at ``xy``'s range along it."""
    c, s = math.cos(ray.bearing), math.sin(ray.bearing)
    dx, dy = xy[0] - ray.origin[0], xy[1] - ray.origin[1]
    along = dx * c + dy * s
    if along <= 0.0:
        return math.inf, ray.origin
    return abs(dy * c - dx * s), (ray.origin[0] + along * c, ray.origin[1] + along * s)


def plan_target(
    grid: GridSpec,
    occupied: np.ndarray,
    estimate: TargetEstimate,
    stationary: Bearing | None,
    mobile: Bearing | None,
    robot_xy: tuple[float, float],
    horizon: float,
    previous: PlanTarget | None = None,
    seeks_sight: bool = True,
    person_radius: float = 0.0,
) -> PlanTarget:
    """Choose this cycle's planning target (see the module docstring) at ``estimate.stamp``.

    ``occupied`` is the map (bool (ny, nx)), ``robot_xy`` the robot's position (world m), ``horizon`` (s) how old the
    filter's last fix may be for its estimate to be planned for, ``previous`` the last cycle's choice. A LOST
    estimate says nothing about where on the ray the person is: the middle of the hidden part is looked at then.
    ``seeks_sight`` is False for an ordering without the visibility objective: planning for another point would not
    bring the person into sight, so while the mobile camera does not see them such a plan is for the point of the
    stationary ray at the range of the last target (or of the estimate), while the ray passes within a cell of it
    (the last target itself while within half a cell), and for the estimate until the horizon otherwise. The
    region to see (``PlanTarget.region``) is the person's outline of ``person_radius`` (m) around an estimate, and
    the hidden stretch of the ray around a ray target.
    """
    if stationary is None and mobile is None:
        return PlanTarget(Aim.SEARCHING, None, "SEARCHING: neither camera sees the target")
    # A mobile bearing whose fix was rejected (or gave none) is no sighting either: it matched something else.
    unseen = mobile is None or estimate.state in (TargetState.SUSPECT, TargetState.LOST)
    if seeks_sight and stationary is not None and unseen:
        prior = estimate.position if estimate.state is not TargetState.LOST else None
        keep = previous.target if previous is not None and previous.aim is Aim.RAY else None
        point = hidden_ray_target(grid, occupied, stationary, robot_xy, prior, keep)
        if point is not None:
            return PlanTarget(Aim.RAY, point, "only the stationary camera sees the target: looking along its ray",
                              hidden_stretch(grid, occupied, stationary, robot_xy, point,
                                             predicted_region(estimate, person_radius)))
    if not seeks_sight and stationary is not None and unseen:
        # The person is on the ray, at an unknown range: keep the last target's (or the estimate's) range and follow
        # the ray sideways. The last target, not the estimate, is the anchor, since a coasting estimate drifts off
        # the ray on its last velocity (blind_side: 0.18 m in 3 s), and a stale one compared with each noisy ray
        # against a one-cell threshold came and went with the noise ("no target" in 105 of 600 cycles).
        # A last target within half a cell of the ray stays as it is: moved onto each noisy ray, it jittered by
        # centimetres, and with it precision's goals, which the robot then wandered between.
        kept = previous.target if previous is not None and previous.aim is Aim.ESTIMATE else None
        for anchor in (kept, estimate.position):
            if anchor is None:
                continue
            off, point = _on_ray(anchor, stationary)
            if off <= grid.resolution:
                held = anchor if anchor is kept and off <= 0.5 * grid.resolution else point
                return PlanTarget(Aim.ESTIMATE, held, "the stationary camera still sees the target there",
                                  outline(held, person_radius))
    fresh = estimate.fix_age(estimate.stamp) <= horizon and estimate.state is not TargetState.LOST
    if estimate.position is not None and fresh:
        return PlanTarget(Aim.ESTIMATE, estimate.position, "", outline(estimate.position, person_radius))
    return PlanTarget(Aim.SEARCHING, None, f"SEARCHING: no fix within {horizon:g} s")
