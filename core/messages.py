"""Messages passed between stages and threads: frozen, slotted dataclasses with SI units and world-frame angles.

There is one writer per message stream; readers take the latest value, which is swapped atomically.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose in the world frame: position (m) and yaw (rad, counter-clockwise from +x)."""

    x: float
    y: float
    yaw: float


@dataclass(frozen=True, slots=True)
class Command:
    """A velocity command for a skid-steer base.

    ``v`` is the forward speed (m/s, positive forwards), ``omega`` the turn rate (rad/s, counter-clockwise positive),
    ``stamp`` the time (s) at which the runtime issued it, on the clock of whoever issued it.
    """

    v: float
    omega: float
    stamp: float

    @staticmethod
    def stop(stamp: float) -> "Command":
        return Command(0.0, 0.0, stamp)
