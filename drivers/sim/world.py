"""The simulated world: ground truth of the robot, the subject and the map, advanced in fixed physics steps.

The base behaves like a real one: it tracks the commanded (v, omega) within its acceleration limits, stops by
itself when commands stop arriving (the rFLEX failsafe), and halts on contact instead of passing through obstacles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.angles import wrap_angle
from core.footprint import footprint_clearance
from core.messages import Command, Pose2D
from core.scene import Scene
from drivers.sim.subject import SubjectWalk

#: The base stops when the newest command is older than this (s), like the rFLEX's own failsafe.
COMMAND_TIMEOUT_S = 0.5


@dataclass(frozen=True, slots=True)
class WorldState:
    """Ground truth at time ``t`` (s): robot pose and velocities (m/s, rad/s), subject position (m)."""

    t: float
    robot: Pose2D
    v: float
    omega: float
    subject: tuple[float, float]
    bumped: bool
    #: Distance (m) from the footprint to the nearest obstacle, the border or the person (see ``SimWorld.clearance``).
    clearance: float


class SimWorld:
    """Ground truth for one scene. ``occupied`` (bool (ny, nx)) is the live map and may be edited."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.occupied = scene.obstacle_mask()
        self.walk = SubjectWalk(scene.subject)
        self.t = 0.0
        self.pose = Pose2D(scene.robot.start[0], scene.robot.start[1], scene.robot.yaw)
        self.v = 0.0
        self.omega = 0.0
        self.command = Command.stop(-math.inf)
        self.bumps = 0
        self._bumped = False
        self._clearance = self.clearance()

    def subject_position(self, t: float | None = None) -> tuple[float, float]:
        return self.walk.position(self.t if t is None else t)

    def state(self) -> WorldState:
        return WorldState(
            self.t, self.pose, self.v, self.omega, self.subject_position(), self._bumped, self._clearance
        )

    def set_command(self, command: Command) -> None:
        self.command = command

    def clearance(self, pose: Pose2D | None = None) -> float:
        """Distance (m) from the robot's footprint to the nearest obstacle, the border or the subject's body."""
        p = self.pose if pose is None else pose
        r = self.scene.robot
        walls = footprint_clearance(self.occupied, self.scene.grid, (p.x, p.y), p.yaw, r.footprint)
        sx, sy = self.subject_position()
        body = math.hypot(p.x - sx, p.y - sy) - 0.5 * math.hypot(*r.footprint) - self.scene.subject.radius
        return min(walls, max(body, 0.0))

    def step(self, dt: float) -> None:
        """Advance ground truth by ``dt`` (s)."""
        r = self.scene.robot
        fresh = self.t - self.command.stamp <= COMMAND_TIMEOUT_S
        v_ref = self.command.v if fresh else 0.0
        w_ref = self.command.omega if fresh else 0.0
        v_ref = float(np.clip(v_ref, -r.max_speed, r.max_speed))
        w_ref = float(np.clip(w_ref, -r.max_turn_rate, r.max_turn_rate))
        self.v += float(np.clip(v_ref - self.v, -r.max_accel * dt, r.max_accel * dt))
        self.omega += float(np.clip(w_ref - self.omega, -r.max_turn_accel * dt, r.max_turn_accel * dt))
        # Exact unicycle integration over the step (arc), so the result does not depend on the step size.
        yaw = self.pose.yaw
        if abs(self.omega) > 1e-9:
            new_yaw = yaw + self.omega * dt
            dx = self.v / self.omega * (math.sin(new_yaw) - math.sin(yaw))
            dy = -self.v / self.omega * (math.cos(new_yaw) - math.cos(yaw))
        else:
            new_yaw = yaw
            dx, dy = self.v * dt * math.cos(yaw), self.v * dt * math.sin(yaw)
        candidate = Pose2D(self.pose.x + dx, self.pose.y + dy, wrap_angle(new_yaw))
        self.t += dt
        after = self.clearance(candidate)
        # Only a move into contact needs the clearance before it (moving away from a contact is allowed).
        before = self.clearance() if after <= 0.0 else math.inf
        self._bumped = after <= 0.0 and after <= before
        if self._bumped:
            # Contact: the bumper stops the base where it was.
            self.bumps += 1
            self.v = 0.0
            self.omega = 0.0
            self._clearance = before
        else:
            self.pose = candidate
            self._clearance = after
