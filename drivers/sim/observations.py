"""Simulated bearing observations: the true bearing from each camera to the subject, with Gaussian noise.

A camera that has no line of sight to the subject reports nothing. This is the "ideal observations" source; the
vision pipeline replaces it with rendered images and correspondence.
"""

from __future__ import annotations

import numpy as np

from core.angles import wrap_angle
from core.geometry import bearing
from core.messages import Bearing, Pose2D
from core.visibility import line_of_sight
from drivers.sim.world import SimWorld


class SimulatedBearings:
    """Bearings of the subject from the stationary camera and from the robot's camera (at the robot's centre)."""

    def __init__(self, world: SimWorld, noise: float, rng: np.random.Generator):
        self.world = world
        self.noise = noise
        self.rng = rng

    def observe(self, name: str, origin: tuple[float, float], now: float) -> Bearing | None:
        """The bearing (rad, world) of the subject from a camera ``name`` at ``origin`` (world m) at ``now`` (s), or
        None without a line of sight on the live map."""
        target = self.world.subject_position()
        if not line_of_sight(self.world.occupied, self.world.scene.grid, origin, target):
            return None
        b = bearing(origin, target) + (self.rng.normal(0.0, self.noise) if self.noise > 0 else 0.0)
        return Bearing(name, origin, wrap_angle(b), now, 1.0)

    def step(self, robot_pose: Pose2D, now: float) -> tuple[Bearing | None, Bearing | None]:
        """This cycle's (stationary, mobile) bearings; the mobile origin is the robot's reported position."""
        cam = self.world.scene.camera.position
        true_robot = (self.world.pose.x, self.world.pose.y)
        stationary = self.observe("stationary", cam, now)
        mobile = self.observe("mobile", true_robot, now)
        if mobile is not None:
            # The estimator triangulates from where the robot believes it is, as on the real system.
            mobile = Bearing(mobile.camera, (robot_pose.x, robot_pose.y), mobile.bearing, now, mobile.score)
        return stationary, mobile
