"""The runtime: stage threads at their rates; E-STOP and the teleop deadman.

The threads are real, but they run on a manual clock (``app.clock.ManualClock``): the test advances simulated time
and every stage runs each cycle it is due, deterministically, with no sleeps. Two end-to-end tests, marked
``wallclock``, run on the wall clock: the rates measured on real time, and the sim-rflex link (which is paced to
real time by its pty and watchdog).
"""

from __future__ import annotations

import itertools
import math
import threading
import time

import pytest
from support import wait_for

from app.clock import ManualClock
from app.pipeline import EStop, Pipeline, ResetEStop, SetTracking
from app.runtime import TELEOP_DEADMAN_S, LoopMeter, Runtime, StageThread
from app.setup import SetupOptions, build_setup


@pytest.fixture
def clock():
    return ManualClock()


@pytest.fixture
def runtime(scene, clock):
    """A runtime on the manual clock, started, its four stages asleep between cycles."""
    rt = Runtime(build_setup(scene), clock=clock, wait=clock.wait)
    rt.start()
    clock.settle(threads=4)
    clock.advance(0.2)
    assert rt.snapshot is not None
    yield rt
    rt.stop()


@pytest.fixture
def wall_runtime(scene):
    rt = Runtime(build_setup(scene))
    rt.start()
    assert wait_for(lambda: rt.snapshot is not None, 2.0)
    yield rt
    rt.stop()




def test_loop_meter_reports_rate_mean_and_p95():
    meter = LoopMeter(window=50)
    assert meter.summary() == (0.0, 0.0, 0.0, 0.0)
    for k in range(50):
        meter.record(start=k * 0.1, duration=0.001 if k < 45 else 0.010, overran=False)
    hz, mean_ms, p95_ms, max_ms = meter.summary()
    assert hz == pytest.approx(10.0)
    assert mean_ms == pytest.approx(1.9)
    assert 1.0 <= p95_ms <= 10.0 and max_ms == pytest.approx(10.0)


def test_stage_thread_runs_at_its_rate_is_daemonic_and_stops(clock):
    calls: list[float] = []
    t = StageThread("probe", 50.0, lambda now, dt: calls.append(now), clock, wait=clock.wait)
    assert t._thread.daemon
    t.start()
    clock.settle(threads=1)
    clock.advance(1.01)
    assert calls == pytest.approx([k / 50.0 for k in range(51)]), "one call per period, on the deadline"
    stats = t.stats()
    assert stats.hz == pytest.approx(50.0) and stats.errors == 0 and stats.overruns == 0
    t.stop()
    t.join()
    assert not t.alive
    n = len(calls)
    clock.advance(0.5)
    assert len(calls) == n, "a stopped stage must not run again"


def test_stage_thread_survives_a_failing_step_and_reports_it(clock):
    failures: list[float] = []

    def step(now: float, dt: float) -> None:
        raise RuntimeError("boom")

    t = StageThread("bad", 100.0, step, clock, on_error=failures.append, wait=clock.wait)
    t.start()
    clock.settle(threads=1)
    clock.advance(0.095)
    assert t.stats().errors == 10 and len(failures) == 10
    assert t.alive and "RuntimeError: boom" in t.stats().last_error
    t.stop()
    t.join()


def test_stage_thread_skips_missed_deadlines_instead_of_bursting(clock):
    starts: list[float] = []

    def slow(now: float, dt: float) -> None:
        starts.append(now)
        if len(starts) == 3:
            clock.spend(0.35)  # 3.5 periods: those deadlines are skipped, not replayed back to back

    t = StageThread("slow", 10.0, slow, clock, wait=clock.wait)
    t.start()
    clock.settle(threads=1)
    clock.advance(1.0)
    t.stop()
    t.join()
    assert starts[:3] == pytest.approx([0.0, 0.1, 0.2])
    assert starts[3] == pytest.approx(0.6), "the next cycle is the first deadline after the overrun"
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert min(gaps) == pytest.approx(0.1)
    assert t.stats().overruns == 1


@pytest.mark.wallclock
def test_build_setup_sim_rflex_drives_the_world_through_the_serial_link(scene):
    from app.robots import SimRflexRobot

    rt = Runtime(build_setup(scene, SetupOptions.parse(robot="sim-rflex")))
    assert isinstance(rt.setup.robot, SimRflexRobot)
    rt.start()
    try:
        rt.submit(SetTracking(True))
        start = (rt.setup.world.pose.x, rt.setup.world.pose.y)
        time.sleep(4.0)
        moved = math.dist(start, (rt.setup.world.pose.x, rt.setup.world.pose.y))
        assert moved > 0.3, "the robot should move under tracking through the rFLEX link"
        assert rt.pipeline.snapshot.robot_status.link_ok
    finally:
        rt.stop()


def test_runtime_runs_every_stage_at_its_rate_on_simulated_time(runtime, scene, clock):
    assert type(runtime.pipeline) is Pipeline
    before = {name: s.cycles for name, s in runtime.stats().items()}
    clock.advance(2.0)
    ran = {name: s.cycles - before[name] for name, s in runtime.stats().items()}
    spec = scene.planner
    expected = {"physics": 2.0 * scene.simulation.physics_rate_hz, "sense": 2.0 * spec.control_rate_hz,
                "plan": 2.0 * spec.plan_rate_hz, "control": 2.0 * spec.control_rate_hz}
    # Exactly one cycle per period; +-1 only for where the window's edges fall between deadlines.
    assert all(abs(ran[name] - n) <= 1 for name, n in expected.items()), ran
    assert all(s.errors == 0 and s.overruns == 0 for s in runtime.stats().values())
    lag = runtime.now() - runtime.setup.world.t
    assert -1e-9 <= lag <= 1.0 / scene.simulation.physics_rate_hz + 1e-9, "the world keeps the runtime's clock"
    assert runtime.snapshot.plan is not None


@pytest.mark.wallclock
def test_runtime_uses_the_one_pipeline_and_runs_every_stage_at_its_rate(wall_runtime, scene):
    """On the wall clock, loaded by the rest of the suite: no stage runs ahead of its rate (the schedule is
    drift-free, so that bound is exact up to one cycle) and each keeps most of it. The exact one-cycle-per-period
    count is the manual-clock test's; a +-10 % band on the measured rate failed on two busy cores."""
    runtime = wall_runtime
    assert type(runtime.pipeline) is Pipeline
    t0 = runtime.now()  # read before and after the counts, so the cycles counted lie within the elapsed time
    before = {name: s.cycles for name, s in runtime.stats().items()}
    time.sleep(5.0)
    stats = runtime.stats()
    elapsed = runtime.now() - t0
    assert set(stats) == {"physics", "sense", "plan", "control"}
    spec = scene.planner
    rates = {"physics": scene.simulation.physics_rate_hz, "sense": spec.control_rate_hz, "plan": spec.plan_rate_hz,
             "control": spec.control_rate_hz}
    for name, rate in rates.items():
        ran = stats[name].cycles - before[name]
        assert ran <= elapsed * rate + 1, f"{name} ran {ran} cycles in {elapsed:.2f} s at {rate} Hz"
        assert ran >= 0.5 * elapsed * rate, f"{name} ran only {ran} cycles in {elapsed:.2f} s at {rate} Hz"
    assert all(s.errors == 0 for s in stats.values())
    # The simulated world keeps to the runtime's clock (so the base's command timeout means what it says).
    assert abs(runtime.setup.world.t - runtime.now()) < 0.2
    assert runtime.snapshot is not None and runtime.snapshot.plan is not None


def test_tracking_moves_the_robot_and_estop_stops_it_within_one_cycle(runtime, clock):
    world = runtime.setup.world
    start = (world.pose.x, world.pose.y)
    runtime.submit(SetTracking(True))
    assert clock.run_until(lambda: abs(world.v) > 0.05, 8.0), "tracking should drive the simulated base"
    assert clock.run_until(lambda: math.dist(start, (world.pose.x, world.pose.y)) > 0.05, 5.0)
    t0 = runtime.now()
    runtime.submit(EStop())
    period = 1.0 / runtime.scene.planner.control_rate_hz
    clock.advance(period)
    snap = runtime.snapshot
    assert snap.estopped and (snap.command.v, snap.command.omega) == (0.0, 0.0)
    assert t0 < snap.stamp <= t0 + period, "the stop command goes out in the next control cycle"
    assert clock.run_until(lambda: abs(world.v) < 1e-6, 3.0), "the base decelerates to rest"
    # E-STOP latches: Start does nothing until Reset.
    runtime.submit(SetTracking(True))
    clock.advance(3 * period)
    assert not runtime.snapshot.tracking and runtime.snapshot.estopped
    runtime.submit(ResetEStop())
    runtime.submit(SetTracking(True))
    clock.advance(period)
    assert runtime.snapshot.tracking and not runtime.snapshot.estopped


def test_teleop_drives_while_refreshed_and_the_deadman_stops_it(runtime, clock):
    world = runtime.setup.world
    period = 1.0 / runtime.scene.planner.control_rate_hz
    runtime.teleop(0.3, 0.0)
    clock.advance(period)
    assert runtime.snapshot.command.v == pytest.approx(0.3)
    # Refreshing every cycle keeps it driving past the deadman time...
    for _ in range(round(2 * TELEOP_DEADMAN_S / period)):
        runtime.teleop(0.3, 0.0)
        clock.advance(period)
    assert runtime.snapshot.command.v == pytest.approx(0.3) and world.v > 0.1
    # ...and a lost release (no refresh, no Teleop(0, 0)) ends hand drive within the deadman time plus a cycle,
    # after which the command ramps down within the base's deceleration limit.
    lost = runtime.now()
    assert clock.run_until(lambda: runtime.pipeline.teleop is None, TELEOP_DEADMAN_S + 0.5)
    assert runtime.now() - lost <= TELEOP_DEADMAN_S + period + 0.01
    assert clock.run_until(lambda: runtime.snapshot.command.v == 0.0, 1.0)


def test_stop_ends_every_thread_and_stops_the_base(scene, clock):
    rt = Runtime(build_setup(scene), clock=clock, wait=clock.wait)
    before = threading.active_count()
    rt.start()
    assert threading.active_count() == before + 4
    clock.settle(threads=4)
    rt.teleop(0.3, 0.0)
    clock.advance(0.3)
    rt.stop()
    assert all(not t.alive for t in rt.threads)
    assert (rt.setup.world.command.v, rt.setup.world.command.omega) == (0.0, 0.0)


def test_the_runtime_plays_the_scenes_scripted_events(scene, clock):
    """The console's runtime plays ``[[events]]`` on its clock, as the headless runner does."""
    from dataclasses import replace

    from core.scenario import Action, ScenarioEvent

    events = (ScenarioEvent(at_s=0.5, action=Action.START_TRACKING), ScenarioEvent(at_s=1.5, action=Action.ESTOP))
    rt = Runtime(build_setup(replace(scene, events=events)), clock=clock, wait=clock.wait)
    rt.start()
    try:
        clock.settle(threads=4)
        clock.advance(0.4)
        assert not rt.snapshot.tracking
        clock.advance(0.3)
        assert rt.snapshot.tracking
        clock.advance(1.0)
        assert rt.snapshot.estopped and not rt.snapshot.tracking
    finally:
        rt.stop()
