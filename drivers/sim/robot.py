"""The simulated base behind the Robot protocol: commands go to the world, the pose comes back as odometry."""

from __future__ import annotations

from core.messages import Command, Pose2D
from drivers.robot import RobotStatus, command_fault
from drivers.sim.battery import SimBattery
from drivers.sim.world import SimWorld


class SimRobot:
    """A Robot whose odometry is the world's ground truth (perfect localisation).

    Like every driver it refuses a command :func:`drivers.robot.command_fault` rejects against the scene robot's
    limits: the world gets a stop instead and the fault latches until :meth:`clear_fault`. The world halts the base
    on contact by itself (:meth:`SimWorld.step`); it has no bumper switch, so ``status().bumper`` is None.

    ``battery`` (a :class:`SimBattery`, full by default) drains with the world's motion, on the world's clock, each
    time the status is read; :meth:`set_battery` makes it low for fault injection. The odometry is always current
    (age 0) and there is no link to time (``latency_s`` None).
    """

    def __init__(self, world: SimWorld, battery: SimBattery | None = None):
        self.world = world
        self.battery = battery if battery is not None else SimBattery()
        self._fault = ""
        self._drained_to = world.t  # world time (s) the battery has been drained up to

    def send(self, command: Command) -> None:
        robot = self.world.scene.robot
        refused = command_fault(command, robot.max_speed, robot.max_turn_rate)
        if refused is not None and not self._fault:
            self._fault = refused
        # The stop is stamped on the world's clock: a refused command's own stamp may be as broken as its values.
        self.world.set_command(Command.stop(self.world.t) if self._fault else command)

    def pose(self) -> Pose2D | None:
        return self.world.pose

    def status(self) -> RobotStatus:
        world = self.world
        now = world.t
        # The velocities of the moment stand for the interval since the last read (read at the control rate).
        self.battery.drain(now - self._drained_to, world.v, world.omega)
        self._drained_to = max(self._drained_to, now)
        return RobotStatus(link_ok=True, message="simulated base", battery_v=self.battery.volts, fault=self._fault,
                           odometry_age_s=0.0)

    def set_battery(self, volts: float) -> None:
        """Make the battery read ``volts`` (V) now (fault injection); it drains on from there."""
        self.battery.set_volts(volts)

    def clear_fault(self) -> None:
        """Forget the latched fault; the world already holds a stop, so only later commands move the base."""
        self._fault = ""

    def close(self) -> None:
        self.world.set_command(Command.stop(self.world.t))
