"""The robot's health: how old each data source is, the link's round trip, the battery, graded OK / AMBER / RED.

Pure values and one pure function. :func:`assess` takes what was measured (ages and latency in seconds, the
battery in volts, whether the link is up) and the thresholds (:class:`HealthLimits`, from the rig file's
``[health]`` table or the defaults below) and returns a :class:`Health`: one :class:`Gauge` per source, each with
its value and level. The pipeline builds one every control cycle and puts it in the snapshot; the console colours
the status from it; the recorder writes it and replay shows it as it was.

Grading, per gauge: a value past ``amber`` is AMBER, past ``red`` RED ("past" is above for ages and latency, below
for the battery). A value that is not a finite number (NaN, inf) is RED: nothing vouches for it. ``None`` means
"not measured here" (no link to time on the plain simulated base, no battery report yet) and is OK. A lost link is
RED whatever its last round trip was.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, fields


class Level(enum.IntEnum):
    """How bad a gauge is; ordered, so the worst of several is their ``max``."""

    OK = 0
    AMBER = 1
    RED = 2


@dataclass(frozen=True, slots=True)
class Threshold:
    """The AMBER and RED limits of one gauge, in its unit (s for ages and latency, V for the battery).

    ``rising`` (the default) means larger is worse and needs ``amber < red``; a falling threshold (the battery)
    needs ``amber > red``. Both limits must be finite. Violations raise ValueError saying which.
    """

    amber: float
    red: float
    rising: bool = True

    def __post_init__(self) -> None:
        if not all(isinstance(limit, (int, float)) and not isinstance(limit, bool) and math.isfinite(limit)
                   for limit in (self.amber, self.red)):
            raise ValueError(f"amber and red must be finite numbers, got {self.amber!r} and {self.red!r}")
        if self.rising and not self.amber < self.red:
            raise ValueError(f"amber ({self.amber:g}) must be below red ({self.red:g})")
        if not self.rising and not self.amber > self.red:
            raise ValueError(f"amber ({self.amber:g}) must be above red ({self.red:g}): a lower voltage is worse")

    def level(self, value: float | None) -> Level:
        """The level of ``value``: OK for None (not measured), RED for a non-finite number."""
        if value is None:
            return Level.OK
        if not math.isfinite(value):
            return Level.RED
        # Measured as how far past each limit the value is, in the direction that is worse.
        sign = 1.0 if self.rising else -1.0
        if sign * (value - self.red) > 0.0:
            return Level.RED
        return Level.AMBER if sign * (value - self.amber) > 0.0 else Level.OK


@dataclass(frozen=True, slots=True)
class HealthLimits:
    """Thresholds of every gauge. The defaults are starting points for the ATRV-Mini rig (see its rig file).

    Ages (s): each camera's newest usable frame (the sense stage runs at the control rate, 10 Hz by default), the
    newest odometry report (the rFLEX streams at 10 Hz; the driver calls the link lost after 0.5 s of silence), the
    newest plan while there is a target to plan for (the plan stage runs at 4 Hz by default), and, while tracking,
    the time since the tracking filter was last OK. ``latency_s``: the round trip of a status request on the rFLEX
    link (a few ms on a healthy 115200-baud line). ``battery_v``: falling; a 24 V lead-acid pack (fact sheet §4.6:
    Player counts 20 V as empty, ViCoS's lowest band starts at 23.25 V).
    """

    stationary_camera_age_s: Threshold = Threshold(0.5, 2.0)
    mobile_camera_age_s: Threshold = Threshold(0.5, 2.0)
    odometry_age_s: Threshold = Threshold(0.3, 1.0)
    plan_age_s: Threshold = Threshold(2.0, 5.0)
    fix_age_s: Threshold = Threshold(2.0, 10.0)
    latency_s: Threshold = Threshold(0.1, 0.5)
    battery_v: Threshold = Threshold(23.25, 22.0, rising=False)


#: The default thresholds (a rig without a ``[health]`` table, and simulation).
DEFAULT_HEALTH_LIMITS = HealthLimits()

#: The ``HealthLimits`` fields, as a rig file's ``[health]`` table names them.
THRESHOLD_NAMES: tuple[str, ...] = tuple(f.name for f in fields(HealthLimits))


@dataclass(frozen=True, slots=True)
class Gauge:
    """One measured value (s or V; None: not measured here) and its level."""

    value: float | None = None
    level: Level = Level.OK


@dataclass(frozen=True, slots=True)
class Health:
    """Every gauge of one moment (see the module doc). ``stamp`` is the pipeline time (s) it was measured at.

    ``link`` holds the link's round trip (s) and is RED while the link is down; ``fix`` is the time since the
    tracking filter was last OK; the ages are seconds since the source last delivered (since the pipeline started,
    if it never has).
    """

    stamp: float = 0.0
    stationary_camera: Gauge = Gauge()
    mobile_camera: Gauge = Gauge()
    odometry: Gauge = Gauge()
    plan: Gauge = Gauge()
    fix: Gauge = Gauge()
    link: Gauge = Gauge()
    battery: Gauge = Gauge()

    @property
    def level(self) -> Level:
        """The worst level of any gauge."""
        return max(gauge.level for _, gauge in self.gauges())

    def gauges(self) -> tuple[tuple[str, Gauge], ...]:
        """(name, gauge) in display order; names are the field names."""
        return tuple((f.name, getattr(self, f.name)) for f in fields(self) if f.name != "stamp")


#: The health before anything was measured (every gauge unmeasured, OK): the snapshot's default.
UNMEASURED = Health()


def assess(limits: HealthLimits, *, stamp: float, stationary_camera_age_s: float | None,
           mobile_camera_age_s: float | None, odometry_age_s: float | None, plan_age_s: float | None,
           fix_age_s: float | None, latency_s: float | None, link_ok: bool, battery_v: float | None) -> Health:
    """Grade the measured values against ``limits`` (see the module doc); ``stamp`` in s, ages and latency in s,
    the battery in V."""

    def gauge(threshold: Threshold, value: float | None) -> Gauge:
        return Gauge(value, threshold.level(value))

    link = gauge(limits.latency_s, latency_s)
    if not link_ok:
        link = Gauge(latency_s, Level.RED)
    return Health(
        stamp=stamp,
        stationary_camera=gauge(limits.stationary_camera_age_s, stationary_camera_age_s),
        mobile_camera=gauge(limits.mobile_camera_age_s, mobile_camera_age_s),
        odometry=gauge(limits.odometry_age_s, odometry_age_s),
        plan=gauge(limits.plan_age_s, plan_age_s),
        fix=gauge(limits.fix_age_s, fix_age_s),
        link=link,
        battery=gauge(limits.battery_v, battery_v),
    )
