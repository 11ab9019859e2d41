"""The health indicators react to faults: the snapshot's Health and the status block's level and colour.

On the manual clock (``app.clock.ManualClock``), the plain simulated base with a low battery, in the real runtime.
Through the pty, the rFLEX driver against the simulated base (which runs on the wall clock, as the robot would):
unplug (the pty closed), silence (the base stops replying) and a low battery reported in SYS_STATUS. Each test
drives the pipeline's stages itself at 10 Hz of wall time and bounds how long each change may take.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from app.clock import ManualClock
from app.console.status import LEVEL_COLOURS, health_summary, status_html
from app.pipeline import Pipeline, Snapshot
from app.robots import RobotKind, SimRflexRobot, make_robot, make_world
from app.runtime import Runtime
from app.setup import build_setup
from core.health import DEFAULT_HEALTH_LIMITS, Level
from core.scene import load_scene
from drivers.rflex.sim_base import FaultConfig
from drivers.sim.observations import SimulatedBearings
from drivers.sim.robot import SimRobot

LIMITS = DEFAULT_HEALTH_LIMITS
#: Thread wake-ups on a loaded machine may be late by tens of milliseconds (two cores, many test processes).
JITTER_S = 0.15
#: The control period of these tests (s), the console's default rate.
PERIOD_S = 0.1


def shown_level(snap: Snapshot) -> Level:
    """The level the status block shows: its data attribute, checked against its edge colour."""
    text = status_html(snap, {})
    match = re.search(r'border-left:4px solid (#[0-9a-f]{6})[^>]*data-health="(\w+)"', text)
    assert match is not None, text
    level = Level[match.group(2)]
    assert match.group(1) == LEVEL_COLOURS[level][0]
    return level


# ---- on the manual clock: the plain simulated base in the real runtime


@pytest.fixture
def manual():
    """The console's runtime on the plain simulated base, on a manual clock, started and settled."""
    clock = ManualClock()
    rt = Runtime(build_setup(load_scene("paper_room")), clock=clock, wait=clock.wait)
    assert isinstance(rt.setup.robot, SimRobot)
    rt.start()
    try:
        clock.settle(threads=4)
        yield rt, rt.setup.robot, clock
    finally:
        rt.stop()


def test_a_low_battery_on_the_simulated_base_turns_the_status_amber_then_red_within_a_cycle(manual) -> None:
    rt, robot, clock = manual
    clock.advance(1.0)
    battery = rt.snapshot.health.battery
    assert battery.level is Level.OK and 25.0 < battery.value < LIMITS.battery_v.amber + 3.0
    robot.set_battery(23.0)
    clock.advance(PERIOD_S)
    snap = rt.snapshot
    assert snap.health.battery.level is Level.AMBER and snap.health.battery.value == pytest.approx(23.0, abs=0.01)
    assert shown_level(snap) is Level.AMBER and "AMBER: battery 23.0 V" in status_html(snap, {})
    robot.set_battery(21.5)
    clock.advance(PERIOD_S)
    assert rt.snapshot.health.battery.level is Level.RED and shown_level(rt.snapshot) is Level.RED


def test_the_simulated_battery_drains_faster_while_driving(manual) -> None:
    rt, _, clock = manual
    clock.advance(0.2)
    start = rt.snapshot.health.battery.value
    clock.advance(2.0)
    idle = start - rt.snapshot.health.battery.value
    for _ in range(20):  # turning in place: nothing to bump into
        rt.teleop(0.0, 1.0)
        clock.advance(PERIOD_S)
    assert abs(rt.setup.world.omega) > 0.9
    turning = rt.snapshot.health.battery.value
    assert idle > 0.0
    # Turning at 1 rad/s draws 5.5 A instead of 1.5 A: the reading sags at once (0.2 V) and falls faster.
    assert start - turning > 0.15 > 100 * idle


# ---- through the pty: the rFLEX driver against the simulated base, on the wall clock


@dataclass
class Bench:
    """A pipeline on the sim-rflex robot, its stages called by the test at wall-clock times."""

    pipeline: Pipeline
    robot: SimRflexRobot
    t0: float

    cycles: int = 0

    def cycle(self) -> Snapshot:
        now = time.monotonic() - self.t0
        self.robot.world.step(PERIOD_S)
        self.pipeline.sense(now)
        if self.cycles % 4 == 0:  # the plan stage's 2.5 Hz: well inside its AMBER age
            self.pipeline.plan(now)
        self.pipeline.control(now, PERIOD_S)
        self.cycles += 1
        snap = self.pipeline.snapshot
        assert snap is not None
        return snap

    def until(self, done: Callable[[Snapshot], bool], timeout_s: float, what: str) -> tuple[float, Snapshot]:
        """Run cycles every ``PERIOD_S`` until ``done(snapshot)``; (seconds it took, that snapshot)."""
        start = time.monotonic()
        while True:
            snap = self.cycle()
            if done(snap):
                return time.monotonic() - start, snap
            if time.monotonic() - start > timeout_s:
                pytest.fail(f"timed out after {timeout_s} s waiting for {what}: {snap.health}")
            time.sleep(PERIOD_S)


@pytest.fixture
def bench():
    scene = load_scene("paper_room")
    world = make_world(RobotKind.SIM_RFLEX, scene)
    robot, close = make_robot(RobotKind.SIM_RFLEX, world, seed=0)
    assert isinstance(robot, SimRflexRobot)
    pipeline = Pipeline(scene, robot, SimulatedBearings(world, 0.0, np.random.default_rng(0)), tracking=False)
    b = Bench(pipeline, robot, time.monotonic())
    try:
        # Healthy first: odometry streaming, a status reply timed, the battery read.
        b.until(lambda s: s.health.level is Level.OK and s.health.link.value is not None
                and s.health.battery.value is not None, 3.0, "a healthy link")
        yield b
    finally:
        close()


@pytest.mark.wallclock  # the rFLEX driver and the simulated base over a pty, in real time
def test_healthy_link_shows_its_round_trip_odometry_age_and_battery(bench: Bench) -> None:
    snap = bench.cycle()
    health = snap.health
    assert 0.0 < health.link.value < LIMITS.latency_s.amber, health.link
    assert 0.0 <= health.odometry.value < LIMITS.odometry_age_s.amber, health.odometry
    assert health.battery.value == pytest.approx(bench.robot.base.battery_v(), abs=0.01)
    assert shown_level(snap) is Level.OK
    print(f"\nhealthy pty link: round trip {health.link.value * 1e3:.1f} ms, odometry age "
          f"{health.odometry.value * 1e3:.0f} ms, battery {health.battery.value:.2f} V")


@pytest.mark.wallclock  # the rFLEX driver and the simulated base over a pty, in real time
def test_unplug_turns_the_link_red_at_once_and_the_status_recovers_after_the_replug(bench: Bench) -> None:
    bench.robot.base.unplug(1.5)
    took, snap = bench.until(lambda s: s.health.link.level is Level.RED, 0.5 + JITTER_S, "the link RED")
    assert not snap.robot_status.link_ok and shown_level(snap) is Level.RED
    took_odometry, snap = bench.until(lambda s: s.health.odometry.level is Level.RED,
                                      LIMITS.odometry_age_s.red + JITTER_S, "odometry RED")
    assert snap.health.odometry.value > LIMITS.odometry_age_s.red
    assert "RED: odometry" in status_html(snap, {}) and "link" in status_html(snap, {})
    back, snap = bench.until(lambda s: s.health.level is Level.OK, 1.5 + 2.0 + JITTER_S, "health OK again")
    assert shown_level(snap) is Level.OK and snap.robot_status.link_ok
    print(f"\nunplug: link RED after {took * 1e3:.0f} ms, odometry RED {took_odometry * 1e3:.0f} ms later, "
          f"OK again {back:.2f} s after that")


@pytest.mark.wallclock  # the rFLEX driver and the simulated base over a pty, in real time
def test_silence_turns_the_status_amber_on_odometry_then_red(bench: Bench) -> None:
    bench.robot.base.silence(1.2)
    seen: list[tuple[float, Level]] = []
    start = time.monotonic()

    def red(snap: Snapshot) -> bool:
        seen.append((time.monotonic() - start, shown_level(snap)))
        return snap.health.level is Level.RED

    took, snap = bench.until(red, 0.5 + JITTER_S + PERIOD_S, "RED")
    # Odometry is late before the driver calls the link lost (0.3 s < 0.5 s): AMBER shows first, then RED.
    amber = [t for t, level in seen if level is Level.AMBER]
    assert amber and amber[0] < took, seen
    assert snap.health.link.level is Level.RED or snap.health.odometry.level is Level.RED
    late = bench.until(lambda s: s.health.link.value is not None and s.health.link.value > LIMITS.latency_s.red,
                       2.0, "the round trip past its red limit")[1]
    assert late.health.link.level is Level.RED
    back, snap = bench.until(lambda s: s.health.level is Level.OK, 3.0, "health OK again")
    assert shown_level(snap) is Level.OK
    print(f"\nsilence: AMBER after {amber[0] * 1e3:.0f} ms, RED after {took * 1e3:.0f} ms, OK {back:.2f} s later")


@pytest.mark.wallclock  # the rFLEX driver and the simulated base over a pty, in real time
def test_a_low_battery_from_the_simulated_base_turns_the_status_amber_then_red(bench: Bench) -> None:
    base = bench.robot.base
    base.set_battery(23.0)
    # The driver asks for the status once a second (§4.6: not too often), so one poll period bounds the change.
    took, snap = bench.until(lambda s: s.health.battery.level is not Level.OK, 1.0 + JITTER_S + PERIOD_S, "AMBER")
    assert snap.health.battery.level is Level.AMBER and snap.health.battery.value == pytest.approx(23.0, abs=0.01)
    assert shown_level(snap) is Level.AMBER and "AMBER: battery 23.0 V" in status_html(snap, {})
    base.set_battery(21.5)
    took_red, snap = bench.until(lambda s: s.health.battery.level is Level.RED, 1.0 + JITTER_S + PERIOD_S, "RED")
    assert snap.health.battery.value == pytest.approx(21.5, abs=0.01) and shown_level(snap) is Level.RED
    print(f"\nlow battery: AMBER after {took * 1e3:.0f} ms, RED after {took_red * 1e3:.0f} ms")


@pytest.mark.wallclock  # the rFLEX driver and the simulated base over a pty, in real time
def test_a_slow_link_turns_the_round_trip_amber_while_the_odometry_stays_fresh(bench: Bench) -> None:
    """Every frame from the base held back 0.2 s: the status round trip is that long (AMBER: 0.1 < 0.2 < 0.5 s),
    while the odometry, which streams, still arrives every 0.1 s."""
    bench.robot.base.set_faults(FaultConfig(delay_s=0.2))
    took, snap = bench.until(lambda s: s.health.link.level is Level.AMBER and s.health.link.value > 0.19,
                             1.0 + 0.2 + JITTER_S + PERIOD_S, "the round trip AMBER")
    slow = snap.health.link.value
    assert slow == pytest.approx(0.2, abs=JITTER_S)
    assert snap.health.odometry.level is Level.OK and snap.robot_status.link_ok
    assert shown_level(snap) is Level.AMBER
    assert re.fullmatch(r"AMBER: link \d+ ms", health_summary(snap.health)[1]), health_summary(snap.health)
    bench.robot.base.set_faults(FaultConfig())
    back, snap = bench.until(lambda s: s.health.level is Level.OK, 1.0 + JITTER_S + PERIOD_S, "health OK again")
    assert snap.health.link.value < LIMITS.latency_s.amber
    print(f"\nslow link (+0.2 s): round trip {slow * 1e3:.0f} ms, AMBER after {took * 1e3:.0f} ms; "
          f"{snap.health.link.value * 1e3:.1f} ms and OK {back:.2f} s after the delay ends")
