"""Messages passed between stages and threads: frozen, slotted dataclasses with SI units and world-frame angles.

There is one writer per message stream; readers take the latest value, which is swapped atomically.
"""

from __future__ import annotations

import enum
import math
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
    def stop(stamp: float) -> Command:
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


class TargetState(enum.Enum):
    """How far the tracking filter trusts its estimate (see :mod:`core.tracking`)."""

    OK = "OK"  # a gated, well-conditioned fix updated the track this cycle
    PREDICTED = "PREDICTED"  # coasting through a short loss (or a weak fix): the covariance grows
    SUSPECT = "SUSPECT"  # this cycle's fix was rejected, or the track is not yet confirmed
    LOST = "LOST"  # no track, or no accepted fix within the filter's horizon


@dataclass(frozen=True, slots=True)
class TargetEstimate:
    """The tracked target: position (world m), its state and covariance, with the last fix's conditioning.

    ``state`` says how far to trust it; ``ok`` is ``state is OK``. ``position`` is the filter's mean (None when there
    has never been a track), ``velocity`` (m/s) likewise, ``covariance`` the 2x2 position covariance (m^2, world
    frame) as nested tuples. ``last_fix_stamp`` (s) is when a fix last updated the track (None: never). ``kappa``
    (m^2/rad^2) and ``score`` belong to this cycle's fix, if any; ``reason`` says what happened to it.
    """

    position: tuple[float, float] | None
    stamp: float
    state: TargetState = TargetState.LOST
    kappa: float | None = None
    score: float | None = None
    reason: str = ""
    velocity: tuple[float, float] | None = None
    covariance: tuple[tuple[float, float], tuple[float, float]] | None = None
    last_fix_stamp: float | None = None

    @property
    def ok(self) -> bool:
        return self.state is TargetState.OK

    def fix_age(self, now: float) -> float:
        """Seconds since a fix last updated the track at ``now`` (s); inf when none ever did."""
        return math.inf if self.last_fix_stamp is None else now - self.last_fix_stamp
