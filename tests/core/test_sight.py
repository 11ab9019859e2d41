"""The columns where the person on the other camera's ray can appear, and column ranges on the ring."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.angles import wrap_angle
from core.grid import GridSpec
from core.messages import Pose2D
from core.panorama import PanoramaCalibration
from core.sight import Sight, arc_columns, intersect_columns, ray_arc

GRID = GridSpec((30, 30), 0.2)  # 6 x 6 m
FREE = np.zeros(GRID.shape, dtype=bool)
CAMERA = Pose2D(0.5, 3.0, 0.0)


def _inside(heading: float, arc: tuple[float, float]) -> bool:
    return (heading - arc[0]) % (2 * math.pi) <= arc[1]


def test_the_arc_holds_every_point_of_the_free_ray_and_nothing_far_off_it():
    robot = Pose2D(3.0, 0.5, 0.7)
    sight = Sight(CAMERA, robot, GRID, FREE, 0.25, math.radians(1.0))
    arc = ray_arc(sight, CAMERA, 0.0, robot)  # the ray y = 3 from x = 0.5 to the wall at x = 6
    for x in (0.6, 2.0, 3.0, 5.9):
        assert _inside(math.atan2(3.0 - 0.5, x - 3.0) - robot.yaw, arc)
    assert not _inside(math.atan2(-0.5, -2.5) - robot.yaw, arc)  # a look-alike low in the room, off the ray
    # An obstacle on the ray shortens it, and the arc with it.
    wall = FREE.copy()
    wall[:, 20] = True  # x in [4.0, 4.2)
    short = ray_arc(Sight(CAMERA, robot, GRID, wall, 0.25, math.radians(1.0)), CAMERA, 0.0, robot)
    assert short[1] < arc[1] and not _inside(math.atan2(2.5, 5.5 - 3.0) - robot.yaw, short)


def test_a_ray_with_no_free_part_gives_no_arc():
    robot = Pose2D(3.0, 0.5, 0.0)
    outside = Pose2D(-1.0, 3.0, math.pi)  # looking away from the room
    assert ray_arc(Sight(outside, robot, GRID, FREE, 0.25, 0.01), outside, 0.0, robot) is None


@pytest.mark.parametrize("direction", [1, -1])
def test_arc_columns_centre_the_window_on_the_arc(direction):
    cal = PanoramaCalibration(width=360, height=90, theta0=0.3, direction=direction)
    arc = (1.0, math.radians(20.0))
    x0, nx = arc_columns(cal, arc, 11)
    assert nx == 21
    centres = [(x0 + k + 5) % 360 for k in range(nx)]
    headings = [float(cal.column_to_heading(c)) for c in centres]
    assert all(abs(wrap_angle(h - 1.0 - math.radians(10.0))) <= math.radians(10.0) + cal.rad_per_column
               for h in headings)
    assert arc_columns(cal, (0.0, 2 * math.pi), 11) == (0, 360)


def test_column_ranges_intersect_across_the_seam():
    assert intersect_columns((350, 20), (0, 30), 360) == (0, 10)
    assert intersect_columns((10, 20), (25, 30), 360) == (25, 5)
    assert intersect_columns((10, 20), (100, 30), 360) is None
    assert intersect_columns((0, 360), (340, 40), 360) == (340, 40)  # the whole ring holds a range across the seam
    assert intersect_columns((340, 40), (0, 360), 360) == (340, 40)
