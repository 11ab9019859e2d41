"""The small protocol every robot base implements: the simulated base, the rFLEX driver, and rFLEX on a pty.

Also the one check every driver applies to a command before it moves anything (:func:`command_fault`): a
non-finite or out-of-range velocity is refused, the base is stopped instead and the refusal latches as a fault
until :meth:`Robot.clear_fault`.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Protocol

from core.limits import VELOCITY_TOLERANCE, as_float
from core.messages import Command, Pose2D

#: Relative slack on the limits in :func:`command_fault`: the controller's (``core.limits``), one value for both
#: checks, since a command computed exactly at a limit may round a few ulps above it.
LIMIT_TOLERANCE = VELOCITY_TOLERANCE


@dataclass(frozen=True, slots=True)
class RobotStatus:
    """What a base reports besides its pose.

    ``link_ok`` is False while the link is down (LINK LOST); ``message`` is a one-line human-readable state.
    ``battery_v`` (V) and ``brake_on`` are None when the base has not reported them. ``fault`` is a non-empty
    one-line reason while a latched fault holds the base stopped (a bumper contact, a refused command) until
    :meth:`Robot.clear_fault`; ``bumper`` is the live bumper state (True while pressed), None when unknown.
    ``odometry_age_s`` is how long ago (s, on the driver's clock, when ``status()`` was called) the newest odometry
    arrived (since the driver started, if none has); ``latency_s`` the link's round trip (s): the last measured
    request-to-reply time, or the wait for an outstanding reply once that is longer. Both are None where there is
    nothing to measure (the plain simulated base has perfect odometry and no link).
    """

    link_ok: bool
    message: str = ""
    battery_v: float | None = None
    brake_on: bool | None = None
    fault: str = ""
    bumper: bool | None = None
    odometry_age_s: float | None = None
    latency_s: float | None = None


class Robot(Protocol):
    """A mobile base that takes velocity commands and reports an odometry pose.

    ``send`` must never block for long (it may queue); the base itself is responsible for stopping when commands
    stop arriving (a watchdog), so a frozen runtime cannot leave it driving. A command :func:`command_fault`
    refuses stops the base and latches a fault, as does a bumper contact; while a fault holds, every command is
    ignored and the base is kept stopped.
    """

    def send(self, command: Command) -> None: ...

    def pose(self) -> Pose2D | None: ...

    def status(self) -> RobotStatus: ...

    def clear_fault(self) -> None:
        """The deliberate reset: forget the latched fault, even with the bumper still pressed (so the operator can
        drive away); the next contact edge or refused command latches again. Commands sent before the reset are
        dropped: only commands sent after it move the base."""
        ...

    def close(self) -> None: ...


def command_fault(command: Command, max_v: float, max_omega: float) -> str | None:
    """None if ``command`` may be sent to a base with these limits, else the one-line reason it is refused.

    ``command.v`` (m/s) and ``command.omega`` (rad/s) must be real numbers, finite, and within ``max_v`` and
    ``max_omega`` in magnitude (up to :data:`LIMIT_TOLERANCE`); limits that are not positive finite numbers refuse
    every command. Drivers refuse rather than clamp: NaN slips through any ``min``/``max`` clamp (``min(1.3, nan)``
    is 1.3), and a value out of range means the stage that computed it is broken, which the operator must see.
    """
    values = []
    for name, value in (("v", getattr(command, "v", None)), ("omega", getattr(command, "omega", None))):
        number = as_float(value)
        if number is None:
            return f"refused command: {name} is not a number ({type(value).__name__})"
        values.append(number)
    v, omega = values
    text = f"refused command v={v:.6g} omega={omega:.6g}"
    if not (math.isfinite(v) and math.isfinite(omega)):
        return text
    # A broken limit must not wave everything through (every comparison with NaN is False).
    if not all(isinstance(m, numbers.Real) and 0.0 < m < math.inf for m in (max_v, max_omega)):
        return f"{text}: the limits ({max_v!r} m/s, {max_omega!r} rad/s) are not positive finite numbers"
    if abs(v) > max_v * (1.0 + LIMIT_TOLERANCE):
        return f"{text}: |v| above {max_v:g} m/s"
    if abs(omega) > max_omega * (1.0 + LIMIT_TOLERANCE):
        return f"{text}: |omega| above {max_omega:g} rad/s"
    return None
