"""The pipeline's health monitor: when each source last delivered, turned into a graded :class:`core.health.Health`.

The sense stage tells the monitor what it got (:meth:`HealthMonitor.sensed`: which cameras gave a usable frame,
whether the tracking filter is OK, whether there is a target to plan for); the control stage asks for the
:class:`Health` of the moment (:meth:`HealthMonitor.measure`) with the robot's status (odometry age, link round trip,
battery: the driver measures those on its own clock) and the latest plan. One writer per field: ``sensed`` is only
called from the sense stage, ``measure`` only from the control stage; both take the pipeline's time (s).

A source that has never delivered is as old as the monitor: ages count from the first time either stage called
it, so a camera that never gives a frame goes AMBER, then RED, like one that stopped.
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
        self._planning_since: float | None = None  # sense stage: since when there is a target to plan for

    def _since(self, now: float) -> float:
        """The monitor's start (the first time a stage called it)."""
        if self._start is None:
            self._start = now
        return self._start

    def sensed(self, now: float, cameras_ok: tuple[bool, bool], estimate: TargetEstimate | None,
               planning: bool) -> None:
        """The sense stage's report at ``now`` (s): fresh frames per camera, the estimate, whether a plan is due."""
        self._since(now)
        for index, ok in enumerate(cameras_ok):
            if ok:
                self._camera_at[index] = now
        if estimate is not None and estimate.ok:
            self._ok_at = now
        if not planning:
            self._planning_since = None
        elif self._planning_since is None:
            self._planning_since = now

    def measure(self, now: float, status: RobotStatus, plan: Plan | None) -> Health:
        """The graded health at ``now`` (s) from the robot's ``status`` and the latest ``plan``.

        The plan's age counts only while there is a target to plan for (since the later of the plan's stamp and
        the moment a target appeared); otherwise it is not measured (None).
        """
        start = self._since(now)

        def age(at: float) -> float:
            return now - max(at, start)

        planning_since = self._planning_since
        plan_age = None
        if planning_since is not None:
            plan_age = age(max(plan.stamp if plan is not None else -math.inf, planning_since))
        return assess(
            self.limits,
            stamp=now,
            stationary_camera_age_s=age(self._camera_at[0]),
            mobile_camera_age_s=age(self._camera_at[1]),
            odometry_age_s=status.odometry_age_s,
            plan_age_s=plan_age,
            fix_age_s=age(self._ok_at),
            latency_s=status.latency_s,
            link_ok=status.link_ok,
            battery_v=status.battery_v,
        )
