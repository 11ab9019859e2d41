"""The pipeline's health monitor: when each source last delivered, turned into a graded :class:`core.health.Health`.

The sense stage tells the monitor what it got (:meth:`HealthMonitor.sensed`: which cameras gave a usable frame,
whether the tracking filter is OK, whether the robot is tracking, whether there is a target to plan for); the
control stage asks for the :class:`Health` of the moment (:meth:`HealthMonitor.measure`) with the robot's status
(odometry age, link round trip, battery: the driver measures those on its own clock) and the latest plan. One writer
per field: ``sensed`` is only called from the sense stage, ``measure`` only from the control stage; both take the
pipeline's time (s).

A source that has never delivered is as old as the monitor: ages count from the first time either stage called
it, so a camera that never gives a frame goes AMBER, then RED, like one that stopped. Two gauges only count while
they matter: the plan's age while there is a target to plan for, the time since the last good fix while the robot
is tracking (idle, nobody needs a fix); each counts from the later of its event and the moment it began to matter,
and is not measured (None) otherwise.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

from core.health import DEFAULT_HEALTH_LIMITS, Health, HealthLimits, assess
from core.messages import TargetEstimate
from core.planner import Plan
from drivers.robot import RobotStatus


@runtime_checkable
class CameraFreshness(Protocol):
    """A bearing source that knows whether each camera's latest step had a usable frame (the vision stage).

    Sources without cameras (the simulated bearings) do not implement it: every step they return counts as a
    fresh frame from both cameras.
    """

    @property
    def frames_ok(self) -> tuple[bool, bool]:
        """(stationary, mobile): whether this step's frame of each camera was new and usable."""
        ...


def frames_ok(source: object) -> tuple[bool, bool]:
    """(stationary, mobile) freshness of ``source``'s latest step; (True, True) for a source without cameras."""
    if isinstance(source, CameraFreshness):
        stationary, mobile = source.frames_ok
        return bool(stationary), bool(mobile)
    return True, True


class HealthMonitor:
    """Ages of the pipeline's sources, graded against ``limits`` (see the module doc)."""

    def __init__(self, limits: HealthLimits | None = None) -> None:
        self.limits = limits if limits is not None else DEFAULT_HEALTH_LIMITS
        self._start: float | None = None
        self._camera_at = [-math.inf, -math.inf]  # sense stage: last step with a usable frame, per camera
        self._ok_at = -math.inf  # sense stage: last step the tracking filter was OK
        self._tracking_since: float | None = None  # sense stage: since when the robot is tracking
        self._planning_since: float | None = None  # sense stage: since when there is a target to plan for

    def _started(self, now: float) -> float:
        """The monitor's start (the first time a stage called it)."""
        if self._start is None:
            self._start = now
        return self._start

    def sensed(self, now: float, cameras_ok: tuple[bool, bool], estimate: TargetEstimate | None, *,
               tracking: bool, planning: bool) -> None:
        """The sense stage's report at ``now`` (s): fresh frames per camera, the estimate, whether the robot is
        tracking and whether a plan is due."""
        self._started(now)
        for index, ok in enumerate(cameras_ok):
            if ok:
                self._camera_at[index] = now
        if estimate is not None and estimate.ok:
            self._ok_at = now
        self._tracking_since = _became(self._tracking_since, tracking, now)
        self._planning_since = _became(self._planning_since, planning, now)

    def measure(self, now: float, status: RobotStatus, plan: Plan | None) -> Health:
        """The graded health at ``now`` (s) from the robot's ``status`` and the latest ``plan`` (see the module doc
        for when the plan's age and the fix's are measured)."""
        start = self._started(now)

        def age(at: float, since: float | None = start) -> float | None:
            return None if since is None else now - max(at, since, start)

        plan_stamp = plan.stamp if plan is not None else -math.inf
        return assess(
            self.limits,
            stamp=now,
            stationary_camera_age_s=age(self._camera_at[0]),
            mobile_camera_age_s=age(self._camera_at[1]),
            odometry_age_s=status.odometry_age_s,
            plan_age_s=age(plan_stamp, self._planning_since),
            fix_age_s=age(self._ok_at, self._tracking_since),
            latency_s=status.latency_s,
            link_ok=status.link_ok,
            battery_v=status.battery_v,
        )


def _became(since: float | None, on: bool, now: float) -> float | None:
    """When a condition that is ``on`` at ``now`` became true (None while it is off)."""
    if not on:
        return None
    return now if since is None else since
