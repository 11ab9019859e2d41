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


@dataclass(frozen=True, slots=True)
class Bearing:
    """A world-frame bearing (rad) to the target from a camera at ``origin`` (world m), with a match ``score``.

    ``score`` is in [0, 1] (1 for ideal simulated observations). ``camera`` names the source ("stationary",
    "mobile").
    """

    camera: str
    origin: tuple[float, float]
    bearing: float
    stamp: float
    score: float = 1.0


@dataclass(frozen=True, slots=True)
class TargetEstimate:
    """The triangulated target position (world m) with its conditioning ``kappa`` (m^2/rad^2) and source scores.

    ``ok`` is False when there is no fix this cycle (a camera lost the target, degenerate geometry, a gated outlier);
    ``position`` then holds the last good fix (or None if there never was one) and ``reason`` says why.
    """

    position: tuple[float, float] | None
    stamp: float
    ok: bool
    kappa: float | None = None
    score: float | None = None
    reason: str = ""
