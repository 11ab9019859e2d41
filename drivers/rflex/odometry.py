"""Host-side odometry from the rFLEX's per-axis cumulative counters (fact sheet §4.4, §6.4, §6.5).

Axis 0 reports a cumulative distance counter, axis 1 a cumulative bearing counter, both signed int32 ticks. The
first report of an axis is only its baseline; afterwards the integrator differences successive readings modulo
2^32 (so it survives int32 wrap-around), rejects implausible steps, and integrates x, y, yaw along circular arcs.
Pure computation: the caller passes the receive time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.angles import wrap_angle
from core.messages import Pose2D
from core.rflex_config import RflexConfig

_SLACK_S = 0.05  # a step may cover this much more time than it is credited with (report jitter)


def counter_delta(new: int, old: int) -> int:
    """``new - old`` for int32 counters that may have wrapped: the difference modulo 2^32, read as signed (§6.5)."""
    return ((new - old + 0x80000000) & 0xFFFFFFFF) - 0x80000000


@dataclass(frozen=True, slots=True)
class OdometryStats:
    """Counts of accepted and rejected per-axis steps."""

    accepted: int
    rejected: int


class OdometryIntegrator:
    """Integrates per-axis counter reports into a pose in the odometry frame (m, rad; starts at ``initial``).

    Reports arrive one per axis per period (§4.4). Distance and bearing steps are combined into one arc when both
    axes have reported for the same period (received within half a period of each other). When one axis's frame
    is lost, the other's steps add up until both have reported in one period again; the counters are cumulative,
    so both then cover the same span, which is integrated as one arc. Pairing by arrival order instead would, after
    one lost frame, pair every distance step with the previous period's turn.
    """

    def __init__(self, config: RflexConfig, initial: Pose2D = Pose2D(0.0, 0.0, 0.0)) -> None:
        self._config = config
        self._period_s = config.odometry_period_us * 1e-6
        self._x, self._y, self._yaw = initial.x, initial.y, initial.yaw
        self._last: dict[int, tuple[int, float]] = {}  # axis -> (counter ticks, receive time s)
        self._pending: dict[int, float] = {}  # axis -> step (m or rad) not yet integrated
        self._pending_time: dict[int, float] = {}  # axis -> receive time (s) of its latest pending step
        self._accepted = 0
        self._rejected = 0

    @property
    def ready(self) -> bool:
        """True once both axes have a baseline, i.e. the pose means something."""
        return 0 in self._last and 1 in self._last

    def pose(self) -> Pose2D | None:
        """The pose including any pending half-step (yaw wrapped to (-pi, pi]), or None before both baselines."""
        if not self.ready:
            return None
        x, y, yaw = _arc(self._x, self._y, self._yaw, self._pending.get(0, 0.0), self._pending.get(1, 0.0))
        return Pose2D(x, y, wrap_angle(yaw))

    def stats(self) -> OdometryStats:
        return OdometryStats(self._accepted, self._rejected)

    def update(self, axis: int, counter: int, now: float) -> bool:
        """Take one report: ``counter`` in ticks, ``now`` the receive time (s). False if the step was rejected.

        A step faster than the configured plausibility speed (§6.4: V/F saw spurious jumps) is dropped and the
        baseline moves to the new counter, so one corrupt reading costs at most two steps and a counter reset
        (base power cycle) costs one.
        """
        if axis not in (0, 1):
            return False
        previous = self._last.get(axis)
        self._last[axis] = (counter, now)
        if previous is None:
            return True
        old_counter, old_time = previous
        ticks = counter_delta(counter, old_counter)
        if axis == 0:
            step = ticks / self._config.ticks_per_m
            limit = self._config.odometry_max_speed_mps
        else:
            step = ticks / self._config.ticks_per_rad
            limit = self._config.odometry_max_rate_rps
        # The base's step spans at least one report period even when host receive times bunch up.
        credited_s = max(now - old_time, self._period_s) + _SLACK_S
        if abs(step) > limit * credited_s:
            self._rejected += 1
            return False
        self._accepted += 1
        self._pending[axis] = self._pending.get(axis, 0.0) + step
        self._pending_time[axis] = now
        # Both axes of one period arrive together; steps received half a period apart belong to different periods.
        if len(self._pending) == 2 and abs(self._pending_time[0] - self._pending_time[1]) < 0.5 * self._period_s:
            self._flush()
        return True

    def _flush(self) -> None:
        self._x, self._y, self._yaw = _arc(self._x, self._y, self._yaw, self._pending.pop(0), self._pending.pop(1))


def _arc(x: float, y: float, yaw: float, distance: float, turn: float) -> tuple[float, float, float]:
    """Advance along a circular arc of length ``distance`` (m) turning by ``turn`` (rad); exact for constant
    curvature over the step. The integrator keeps yaw continuous and wraps it only on output."""
    half = 0.5 * turn
    chord = distance * (math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0)
    heading = yaw + half
    return x + chord * math.cos(heading), y + chord * math.sin(heading), yaw + turn
