"""Simulated bearing observations: the true bearing from each camera to the subject, with Gaussian noise.

A camera that has no line of sight to the subject reports nothing. This is the "ideal observations" source; the
vision pipeline replaces it with rendered images and correspondence. Each observer's noise is ``noise`` (the scene's
``[simulation] bearing_noise``) scaled by its ``heading_sigma / core.scene.HEADING_SIGMA``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from core.angles import wrap_angle
from core.geometry import bearing
from core.messages import Bearing, Pose2D
from core.scene import HEADING_SIGMA
from core.visibility import line_of_sight
from drivers.sim.world import SimWorld


class SimulatedBearings:
    """Bearings of the subject from the stationary cameras and from the robots' cameras (at each robot's centre).

    ``world`` is the first robot's world (its scene holds every observer, its map and subject are the truth);
    ``others`` are the other robots' worlds, in the scene's order (they move their robots; each robot's camera sees
    from its own world's true pose).
    """

    def __init__(self, world: SimWorld, noise: float, rng: np.random.Generator, others: Sequence[SimWorld] = ()):
        self.world = world
        self.worlds = (world, *others)
        self.noise = noise
        self.rng = rng

    def observe(self, name: str, origin: tuple[float, float], now: float,
                sigma: float = HEADING_SIGMA) -> Bearing | None:
        """The bearing (rad, world) of the subject from a camera ``name`` at ``origin`` (world m) at ``now`` (s), or
        None without a line of sight on the live map; ``sigma`` (rad) is the camera's heading σ (the noise scales by
        ``sigma / HEADING_SIGMA``)."""
        target = self.world.subject_position()
        if not line_of_sight(self.world.occupied, self.world.scene.grid, origin, target):
            return None
        noise = self.noise * (sigma / HEADING_SIGMA)
        b = bearing(origin, target) + (self.rng.normal(0.0, noise) if noise > 0 else 0.0)
        return Bearing(name, origin, wrap_angle(b), now, 1.0)

    def _seen_from(self, name: str, world: SimWorld, sigma: float, pose: Pose2D, now: float) -> Bearing | None:
        """A robot camera's bearing: seen from the true pose, placed where the robot believes it is (as on the real
        system, the estimator triangulates from the reported pose)."""
        seen = self.observe(name, (world.pose.x, world.pose.y), now, sigma)
        return None if seen is None else Bearing(seen.camera, (pose.x, pose.y), seen.bearing, now, seen.score)

    def step(self, robot_pose: Pose2D, now: float) -> tuple[Bearing | None, Bearing | None]:
        """This cycle's (stationary, mobile) bearings of the first camera and robot; the mobile origin is the
        robot's reported position."""
        scene = self.world.scene
        stationary = self.observe("stationary", scene.camera.position, now, scene.camera.heading_sigma)
        return stationary, self._seen_from("mobile", self.world, scene.robot.heading_sigma, robot_pose, now)

    def observe_all(self, poses: Sequence[Pose2D], now: float) -> tuple[Bearing | None, ...]:
        """This cycle's bearing from every observer, named as in the scene: each stationary camera's, then each
        robot's from its reported pose in ``poses`` (one per robot, the scene's order)."""
        scene = self.world.scene
        out = [self.observe(c.name, c.position, now, c.heading_sigma) for c in scene.cameras]
        out += [self._seen_from(r.name, w, r.heading_sigma, p, now)
                for r, w, p in zip(scene.robots, self.worlds, poses, strict=True)]
        return tuple(out)
