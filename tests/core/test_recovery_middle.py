"""hidden_ray_target without a prior or a kept target: the middle of the hidden stretch (it raised IndexError: its
sort key indexed the list being sorted, which reads as empty during the sort)."""

from __future__ import annotations

import math

from core.geometry import bearing
from core.messages import Bearing
from core.recovery import hidden_ray_target
from core.scene import load_scene
from core.visibility import line_of_sight


def test_the_middle_of_the_hidden_ray_without_a_prior() -> None:
    scene = load_scene("paper_room")
    occupied = scene.obstacle_mask()
    person = (2.4, 5.34)  # seen by the stationary camera, hidden from the robot's start by the crate
    robot = scene.robot.start
    assert not line_of_sight(occupied, scene.grid, robot, person)
    ray = Bearing("stationary", scene.camera.position, bearing(scene.camera.position, person), 0.0)
    point = hidden_ray_target(scene.grid, occupied, ray, robot, None)
    assert point is not None
    # On the ray, and hidden from the robot.
    direction = (math.cos(ray.bearing), math.sin(ray.bearing))
    offset = (point[0] - ray.origin[0], point[1] - ray.origin[1])
    assert abs(offset[0] * direction[1] - offset[1] * direction[0]) < scene.grid.resolution
    assert not line_of_sight(occupied, scene.grid, robot, point)
