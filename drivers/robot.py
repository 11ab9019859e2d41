"""The small protocol every robot base implements: the simulated base, the rFLEX driver, and rFLEX on a pty."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from core.messages import Command, Pose2D


@dataclass(frozen=True, slots=True)
class RobotStatus:
    """What a base reports besides its pose.

    ``link_ok`` is False while the link is down (LINK LOST); ``message`` is a one-line human-readable state.
    ``battery_v`` (V) and ``brake_on`` are None when the base has not reported them.
    """

    link_ok: bool
    message: str = ""
    battery_v: float | None = None
    brake_on: bool | None = None


class Robot(Protocol):
    """A mobile base that takes velocity commands and reports an odometry pose.

    ``send`` must never block for long (it may queue); the base itself is responsible for stopping when commands
    stop arriving (a watchdog), so a frozen runtime cannot leave it driving.
    """

    def send(self, command: Command) -> None: ...

    def pose(self) -> Pose2D | None: ...

    def status(self) -> RobotStatus: ...

    def close(self) -> None: ...
