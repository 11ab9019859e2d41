"""app.health: the monitor's ages on explicit pipeline times, and the health a pipeline puts in every snapshot."""

from __future__ import annotations

import numpy as np
import pytest

from app.health import HealthMonitor, frames_ok
from app.pipeline import Pipeline
from core.health import Gauge, HealthLimits, Level, Threshold
from core.messages import TargetEstimate, TargetState
from core.scene import load_scene
from drivers.robot import RobotStatus
from drivers.sim.observations import SimulatedBearings
from drivers.sim.robot import SimRobot
from drivers.sim.world import SimWorld

OK_STATUS = RobotStatus(link_ok=True, battery_v=25.0, odometry_age_s=0.05, latency_s=0.004)


def _estimate(ok: bool, t: float) -> TargetEstimate:
    return TargetEstimate((1.0, 1.0), t, TargetState.OK if ok else TargetState.LOST)


class _Plan:
    def __init__(self, stamp: float) -> None:
        self.stamp = stamp


def test_sources_that_never_delivered_age_from_the_monitors_start() -> None:
    monitor = HealthMonitor()
    monitor.sensed(10.0, (False, False), None, tracking=True, planning=False)
    health = monitor.measure(12.5, OK_STATUS, None)
    assert health.stationary_camera.value == pytest.approx(2.5) and health.stationary_camera.level is Level.RED
    assert health.fix.value == pytest.approx(2.5) and health.fix.level is Level.AMBER
    assert health.plan.value is None and health.plan.level is Level.OK  # nothing to plan for: not measured


def test_the_fix_counts_only_while_tracking_and_from_when_tracking_began() -> None:
    monitor = HealthMonitor()
    monitor.sensed(0.0, (True, True), _estimate(True, 0.0), tracking=False, planning=False)
    monitor.sensed(40.0, (True, True), _estimate(False, 40.0), tracking=False, planning=False)
    assert monitor.measure(40.0, OK_STATUS, None).fix == Gauge(None, Level.OK)  # idle: nobody needs a fix
    monitor.sensed(50.0, (True, True), _estimate(False, 50.0), tracking=True, planning=False)
    assert monitor.measure(50.5, OK_STATUS, None).fix == Gauge(0.5, Level.OK)  # not 50.5 s: tracking just began
    monitor.sensed(53.0, (True, True), _estimate(False, 53.0), tracking=True, planning=False)
    assert monitor.measure(53.0, OK_STATUS, None).fix.level is Level.AMBER
    monitor.sensed(53.1, (True, True), _estimate(True, 53.1), tracking=True, planning=False)
    assert monitor.measure(53.2, OK_STATUS, None).fix.value == pytest.approx(0.1)


def test_each_camera_ages_on_its_own() -> None:
    monitor = HealthMonitor()
    for k in range(10):
        monitor.sensed(0.1 * k, (True, k < 3), _estimate(True, 0.1 * k), tracking=True, planning=False)
    health = monitor.measure(0.95, OK_STATUS, None)
    assert health.stationary_camera.value == pytest.approx(0.05) and health.stationary_camera.level is Level.OK
    assert health.mobile_camera.value == pytest.approx(0.75) and health.mobile_camera.level is Level.AMBER
    assert health.fix.value == pytest.approx(0.05)


def test_plan_age_counts_only_while_there_is_a_target() -> None:
    monitor = HealthMonitor()
    monitor.sensed(0.0, (True, True), None, tracking=False, planning=False)
    monitor.sensed(30.0, (True, True), None, tracking=False, planning=True)  # a target appears after 30 s of searching
    # The old plan of t = 1 does not make the plan 29 s late: the age counts from when planning was due.
    assert monitor.measure(30.1, OK_STATUS, _Plan(1.0)).plan.value == pytest.approx(0.1)  # type: ignore[arg-type]
    assert monitor.measure(32.0, OK_STATUS, _Plan(31.5)).plan.value == pytest.approx(0.5)  # type: ignore[arg-type]
    late = monitor.measure(37.0, OK_STATUS, _Plan(31.5))  # type: ignore[arg-type]
    assert late.plan.level is Level.RED
    monitor.sensed(37.1, (True, True), None, tracking=False, planning=False)
    assert monitor.measure(37.2, OK_STATUS, _Plan(31.5)).plan.value is None  # type: ignore[arg-type]


def test_robot_status_feeds_odometry_link_and_battery() -> None:
    monitor = HealthMonitor(HealthLimits(battery_v=Threshold(24.0, 23.0, rising=False)))
    status = RobotStatus(link_ok=False, battery_v=23.5, odometry_age_s=1.2, latency_s=0.9)
    health = monitor.measure(0.0, status, None)
    assert (health.odometry.level, health.link.level, health.battery.level) == (Level.RED, Level.RED, Level.AMBER)
    assert health.battery.value == 23.5 and health.link.value == 0.9


def test_frames_ok_of_a_source_without_cameras_is_always_fresh() -> None:
    class Vision:
        frames_ok = (True, False)

    assert frames_ok(object()) == (True, True)
    assert frames_ok(Vision()) == (True, False)


def _pipeline() -> tuple[Pipeline, SimWorld, SimRobot]:
    scene = load_scene("paper_room")
    world = SimWorld(scene)
    robot = SimRobot(world)
    return Pipeline(scene, robot, SimulatedBearings(world, 0.0, np.random.default_rng(0))), world, robot


def test_every_snapshot_carries_the_graded_health() -> None:
    pipeline, world, _ = _pipeline()
    for k in range(20):
        pipeline.sense(0.1 * k)
        pipeline.plan(0.1 * k)
        pipeline.control(0.1 * k, 0.1)
        world.step(0.1)
    health = pipeline.snapshot.health
    assert health.stamp == pytest.approx(1.9)
    assert health.odometry.value == 0.0 and health.link.value is None and health.link.level is Level.OK
    assert 25.0 < health.battery.value < 25.6 and health.battery.level is Level.OK
    assert health.stationary_camera.value == 0.0 and health.mobile_camera.value == 0.0


def test_a_low_simulated_battery_turns_the_snapshot_red() -> None:
    pipeline, _, robot = _pipeline()
    pipeline.sense(0.0)
    pipeline.control(0.0, 0.1)
    assert pipeline.snapshot.health.battery.level is Level.OK
    robot.set_battery(23.0)
    pipeline.control(0.1, 0.1)
    assert pipeline.snapshot.health.battery.level is Level.AMBER
    robot.set_battery(21.5)
    pipeline.control(0.2, 0.1)
    battery = pipeline.snapshot.health.battery
    assert battery.value == pytest.approx(21.5, abs=1e-3) and battery.level is Level.RED


def test_a_stalled_sense_stage_ages_both_cameras() -> None:
    pipeline, _, _ = _pipeline()
    pipeline.sense(0.0)
    pipeline.control(0.0, 0.1)
    pipeline.control(0.6, 0.1)  # sensing stopped: no frame for 0.6 s
    health = pipeline.snapshot.health
    assert health.stationary_camera.level is Level.AMBER and health.mobile_camera.level is Level.AMBER


def test_the_setups_bearing_tap_passes_the_cameras_freshness_through() -> None:
    from app.setup import BearingTap

    class Vision:
        frames_ok = (False, True)

        def step(self, robot_pose, now):
            return None, None

    assert frames_ok(BearingTap(Vision())) == (False, True)
    assert frames_ok(BearingTap(SimulatedBearings(SimWorld(load_scene("paper_room")), 0.0,
                                                  np.random.default_rng(0)))) == (True, True)
