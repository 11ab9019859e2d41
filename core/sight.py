"""Where one camera can see the person, given the other camera's ray: the panorama columns a ray segment spans.

The person stands on the stationary camera's ray, in its free, in-room part before the first obstacle
(:func:`core.recovery.ray_segment`). Seen from the mobile camera, that segment spans an arc of headings, and the
person's window can only be centred within it, widened by the person's angular half-width and the heading noise of
both cameras. Searching only those columns means a distractor of the person's colour elsewhere is never matched
(issue 10, item 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.angles import wrap_angle
from core.grid import GridSpec
from core.messages import Pose2D
from core.panorama import PanoramaCalibration
from core.recovery import ray_segment
from core.window_search import SearchArea

#: Heading noise standard deviations allowed for on each side of the ray: 3 sigma holds 99.7 % of the headings.
SIGMAS = 3.0


@dataclass(frozen=True, slots=True, eq=False)
class Sight:
    """What a step needs to constrain one camera's search to the other's ray.

    ``stationary`` is the stationary camera's world pose (yaw = its mount yaw), ``mobile`` the robot's (its camera's)
    world pose; ``occupied`` the map (bool (ny, nx) on ``grid``); ``person_radius`` (m) the person's radius and
    ``heading_sigma`` (rad) each camera's heading noise.
    """

    stationary: Pose2D
    mobile: Pose2D
    grid: GridSpec
    occupied: np.ndarray
    person_radius: float
    heading_sigma: float


def ray_arc(sight: Sight, origin: Pose2D, heading: float, viewer: Pose2D) -> tuple[float, float] | None:
    """The arc of ``viewer``-frame headings (rad) in which the person on ``origin``'s ray can appear.

    ``heading`` is the person's heading in ``origin``'s camera frame (rad). Returns ``(start, width)``: headings from
    ``start`` counter-clockwise over ``width`` (rad, at most 2π), or None when the ray has no free, in-room part.
    """
    bearing = float(wrap_angle(origin.yaw + heading))
    points = ray_segment(sight.grid, sight.occupied, (origin.x, origin.y), bearing)
    if len(points) == 0:
        return None
    dx, dy = points[:, 0] - viewer.x, points[:, 1] - viewer.y
    seen_at = np.maximum(np.hypot(dx, dy), sight.person_radius)  # (n,) m from the viewer
    from_origin = np.hypot(points[:, 0] - origin.x, points[:, 1] - origin.y)
    # A heading error at the origin swings the point sideways by from_origin * sigma, i.e. by that over seen_at
    # radians from the viewer; the viewer's own heading adds its sigma.
    spread = np.arctan2(sight.person_radius, seen_at) + SIGMAS * sight.heading_sigma * (1.0 + from_origin / seen_at)
    centre = np.arctan2(dy, dx) - viewer.yaw
    reference = float(centre[0])
    relative = np.asarray(wrap_angle(centre - reference))  # the segment's headings are contiguous: no wrap inside
    lo, hi = float(np.min(relative - spread)), float(np.max(relative + spread))
    return reference + lo, min(hi - lo, 2.0 * math.pi)


def arc_columns(calibration: PanoramaCalibration, arc: tuple[float, float], window: int) -> tuple[int, int]:
    """The window x-positions ``(x0, nx)`` (mod W) whose centre column lies in the heading ``arc`` (start, width)."""
    W = calibration.width
    columns = math.ceil(arc[1] / calibration.rad_per_column) + 1
    if columns >= W:
        return 0, W
    first = arc[0] if calibration.direction > 0 else arc[0] + arc[1]  # the arc's end at the lowest column
    centre = float(calibration.heading_to_column(first))
    return int(math.floor(centre - (window - 1) / 2.0)) % W, columns


def intersect_columns(a: tuple[int, int], b: tuple[int, int], width: int) -> tuple[int, int] | None:
    """The overlap of two column ranges ``(x0, n)`` on a ring of ``width`` columns (the larger piece when there are
    two), or None if they are disjoint. A range of ``width`` or more columns is the whole ring."""
    if a[1] >= width:
        return b if b[1] < width else (0, width)
    if b[1] >= width:
        return a
    best: tuple[int, int] | None = None
    offset = (b[0] - a[0]) % width
    for start in (offset, offset - width):  # b's range, and the same range one turn back
        lo, hi = max(0, start), min(a[1], start + b[1])
        if hi > lo and (best is None or hi - lo > best[1]):
            best = ((a[0] + lo) % width, hi - lo)
    return best


def constrain(area: SearchArea, columns: tuple[int, int], width: int) -> SearchArea:
    """``area`` with its window x-positions cut to ``columns`` = (x0, n); the columns alone if they do not meet."""
    overlap = intersect_columns((area.x0, area.nx), columns, width)
    x0, nx = overlap if overlap is not None else columns
    return SearchArea(x0, area.y0, nx, area.ny)
