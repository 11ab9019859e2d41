"""The bodies of the messages between nodes (frozen, slotted; encoded by ``app.recording.codec``).

Times are UNIX seconds on the sender's wall clock (nodes on other hosts share no other clock; keep them within
``app.net.envelope.MAX_FUTURE_S`` with NTP). Positions world metres, angles world radians.

The bearing key carries a ``core.messages.Bearing`` (stamped at its frame's time) or ``None`` for a frame in which
the camera found nobody, so a camera that sees nothing is still heard from.
"""

from __future__ import annotations

from dataclasses import dataclass

from core.messages import Command, Pose2D
from drivers.robot import RobotStatus


@dataclass(frozen=True, slots=True)
class Odometry:
    """The robot's pose (world m, rad) as its driver reported it at ``stamp`` (UNIX s)."""

    pose: Pose2D
    stamp: float


@dataclass(frozen=True, slots=True)
class RobotReport:
    """A robot node's status: the driver's ``status`` as it is, and whether the node's watchdog holds the base
    (no valid command for ``app.net.robot.WATCHDOG_S``), with the commander it follows ("" for none)."""

    status: RobotStatus
    watchdog: bool
    commander: str


@dataclass(frozen=True, slots=True)
class RobotOrder:
    """What the pipeline sends a robot: a velocity ``command`` (its stamp is the sender's UNIX time) and, when
    ``clear_fault``, the operator's deliberate fault reset before it."""

    command: Command
    clear_fault: bool = False


@dataclass(frozen=True, slots=True)
class Alive:
    """A node's heartbeat: what it is (``app.net.keys.Kind`` value), the scene it runs and its simulation epoch
    (UNIX s; None on hardware), so a console can tell a node of another run from its own."""

    kind: str
    scene: str
    sim_epoch: float | None


@dataclass(frozen=True, slots=True)
class View:
    """One reduced frame of a camera node (``app.net.views``): ``jpeg`` the JPEG's bytes in base64 (the codec is
    JSON), ``stamp`` the frame's time (UNIX s)."""

    jpeg: str
    stamp: float
