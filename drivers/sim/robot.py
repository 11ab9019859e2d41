"""The simulated base behind the Robot protocol: commands go to the world, the pose comes back as odometry."""

from __future__ import annotations

from core.messages import Command, Pose2D
from drivers.robot import RobotStatus
from drivers.sim.world import SimWorld


class SimRobot:
    """A Robot whose odometry is the world's ground truth (perfect localisation)."""

    def __init__(self, world: SimWorld):
        self.world = world

    def send(self, command: Command) -> None:
        self.world.set_command(command)

    def pose(self) -> Pose2D | None:
        return self.world.pose

    def status(self) -> RobotStatus:
        return RobotStatus(link_ok=True, message="simulated base")

    def close(self) -> None:
        self.world.set_command(Command.stop(self.world.t))
