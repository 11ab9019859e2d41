"""The wall-clock runtime: the same ``Pipeline`` as the headless runner, each stage on its own thread at its own rate.

Threads (all daemonic, each the one writer of its state):

* ``physics`` (simulation only) advances the simulated worlds (one per robot) to the wall clock at
  ``simulation.physics_rate_hz``;
* ``sense`` calls ``Pipeline.sense`` at ``planner.control_rate_hz`` (writes pose and target estimate);
* ``plan`` calls ``Pipeline.plan`` at ``planner.plan_rate_hz`` (writes the plan);
* ``control`` calls ``Pipeline.control`` at ``planner.control_rate_hz`` (drains operator commands, writes the command
  and the snapshot). It also runs the teleoperation deadman, and hands each snapshot to the run's recorder
  (``app.recording.recorder.ThreadedRecorder``: a bounded queue, encoded and written on the recorder's own thread).

The console only reads ``Runtime.pipeline.snapshot`` and submits commands, so a slow or vanished browser can never
stall a stage. The set-up (robot, bearings, world) comes from ``app.setup.build_setup``, the one factory.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.clock import wall_wait
from app.estop import EStopLatch
from app.events import EventLog
from app.pipeline import OperatorCommand, Pipeline, Snapshot, Teleop
from app.recording.recorder import ThreadedRecorder
from app.scenario import ScenarioPlayer
from app.setup import Setup
from app.warmup import warmup
from core.messages import Command

#: A hand-drive command that has not been refreshed for this long (s) is replaced by a stop (lost release, lost tab).
TELEOP_DEADMAN_S = 0.5

log = logging.getLogger("viewpoint")


@dataclass(frozen=True, slots=True)
class LoopStats:
    """Measured behaviour of one loop over its recent window: rate (Hz), mean and p95 cycle time (ms)."""

    name: str
    target_hz: float
    hz: float
    mean_ms: float
    p95_ms: float
    max_ms: float
    cycles: int
    overruns: int
    errors: int
    last_error: str = ""


class LoopMeter:
    """Bounded record of cycle start times and durations; one writer (its loop), any number of readers."""

    def __init__(self, window: int = 200):
        self._starts: deque[float] = deque(maxlen=window)
        self._durations: deque[float] = deque(maxlen=window)
        self.cycles = 0
        self.overruns = 0

    def record(self, start: float, duration: float, overran: bool) -> None:
        self._starts.append(start)
        self._durations.append(duration)
        self.cycles += 1
        self.overruns += int(overran)

    def summary(self) -> tuple[float, float, float, float]:
        """(hz, mean_ms, p95_ms, max_ms) over the window; zeros before two cycles have run."""
        starts = list(self._starts)
        durations = np.asarray(list(self._durations), dtype=np.float64)
        if len(starts) < 2 or durations.size == 0:
            return (0.0, 0.0, 0.0, 0.0)
        span = starts[-1] - starts[0]
        hz = (len(starts) - 1) / span if span > 0 else 0.0
        ms = durations * 1e3
        return (hz, float(ms.mean()), float(np.percentile(ms, 95)), float(ms.max()))


class StageThread:
    """Calls ``step(now, dt)`` every ``1 / rate_hz`` seconds of ``clock`` on a daemon thread until stopped.

    ``clock`` reads the time (s) and ``wait(stop, seconds)`` sleeps on it: the wall clock by default, or an
    ``app.clock.ManualClock`` in tests, which runs the same schedule on simulated time.

    The schedule is drift-free (deadlines advance by the period); a cycle that overruns skips the missed deadlines
    instead of bursting to catch up. An exception in ``step`` is counted and reported, the loop keeps running
    (``on_error`` runs first, e.g. to stop the base).
    """

    def __init__(
        self,
        name: str,
        rate_hz: float,
        step: Callable[[float, float], None],
        clock: Callable[[], float],
        phase: float = 0.0,
        on_error: Callable[[float], None] | None = None,
        wait: Callable[[threading.Event, float], None] = wall_wait,
    ):
        self.name = name
        self.rate_hz = rate_hz
        self.period = 1.0 / rate_hz
        self.step = step
        self.clock = clock
        self.phase = phase
        self.on_error = on_error
        self._wait = wait
        self.meter = LoopMeter(window=max(20, int(rate_hz * 5)))
        self.errors = 0
        self.last_error = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"viewpoint-{name}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def join(self, timeout: float = 2.0) -> None:
        if self._thread.is_alive():
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        deadline = self.clock() + self.phase * self.period
        self._wait(self._stop, deadline - self.clock())
        while not self._stop.is_set():
            start = self.clock()
            try:
                self.step(start, self.period)
            except Exception as exc:  # a stage must not die silently: count, report, keep the loop alive
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                log.error("%s loop: %s", self.name, self.last_error)
                if self.on_error is not None:
                    self.on_error(start)
            end = self.clock()
            deadline += self.period
            overran = end > deadline
            if overran:
                deadline = end + (-(end - deadline)) % self.period
            self.meter.record(start, end - start, overran)
            self._wait(self._stop, deadline - self.clock())

    def stats(self) -> LoopStats:
        hz, mean_ms, p95_ms, max_ms = self.meter.summary()
        return LoopStats(
            self.name, self.rate_hz, hz, mean_ms, p95_ms, max_ms, self.meter.cycles, self.meter.overruns,
            self.errors, self.last_error,
        )


class Runtime:
    """Runs one ``Setup`` (one robot or a team) through one ``Pipeline`` on the wall clock, a thread per stage.

    ``now()`` is seconds since ``start()`` on a monotonic clock; the simulated world's time follows it. Commands
    come in through ``submit`` (any thread) and ``teleop`` (hand drive, with a deadman).
    """

    def __init__(
        self,
        setup: Setup,
        tracking: bool = False,
        clock: Callable[[], float] = time.monotonic,
        latch: EStopLatch | None = None,
        events: EventLog | None = None,
        wait: Callable[[threading.Event, float], None] = wall_wait,
        recording: Callable[[Runtime], ThreadedRecorder] | None = None,
    ):
        self.setup = setup
        self._recording = recording
        #: The recorder of this runtime's run (made by ``recording`` at ``start``, when the run clock starts).
        self.recorder: ThreadedRecorder | None = None
        self.scene = setup.scene
        self._clock = clock
        self._wait = wait
        self._t0 = clock()
        self.pipeline = Pipeline(
            setup.scene, setup.robot, setup.bearings, truth=setup.truth, on_map_changed=setup.map_changed,
            tracking=tracking, latch=latch, events=events, true_speed=setup.true_speed,
            health_limits=setup.health_limits, extra_robots=setup.extra_robots, views=setup.views,
        )
        self.player = ScenarioPlayer(setup.scene)
        # Written only by ``teleop`` (the console side); read by the control thread's deadman.
        self._teleop_refreshed = -math.inf
        self.threads: list[StageThread] = []
        self.started = False

    # ---- clock and commands

    def now(self) -> float:
        return self._clock() - self._t0

    def submit(self, command: OperatorCommand) -> bool:
        """Queue an operator command (any thread); the control stage applies it within one cycle (E-STOP at once)."""
        return self.pipeline.submit(command)

    def teleop(self, v: float, omega: float) -> None:
        """Drive by hand at (v m/s, omega rad/s). Must be refreshed within ``TELEOP_DEADMAN_S`` or the base stops."""
        self._teleop_refreshed = self.now()
        self.pipeline.submit(Teleop(float(v), float(omega)))

    @property
    def snapshot(self) -> Snapshot | None:
        return self.pipeline.snapshot

    # ---- stages

    def _physics(self, now: float, dt: float) -> None:
        # Step every robot's world up to the wall clock so command stamps and the base's failsafe share one time base.
        for world in self.setup.worlds:
            steps = 0
            while world.t + 1e-9 < now and steps < 20:
                world.step(min(dt, now - world.t))
                steps += 1
            if now - world.t > 1.0:
                world.t = now  # fell far behind (a stall): jump rather than replay seconds of physics

    def _sense(self, now: float, dt: float) -> None:
        self.pipeline.sense(now)

    def _plan(self, now: float, dt: float) -> None:
        self.pipeline.plan(now)

    def _control(self, now: float, dt: float) -> None:
        # The scene's scripted events, as operator commands, on the runtime's clock (as the headless runner does).
        self.player.play(self.pipeline, now)
        if self.pipeline.teleop is not None and now - self._teleop_refreshed > TELEOP_DEADMAN_S:
            # Queued before control() drains, so the stop lands in this very cycle.
            self.pipeline.submit(Teleop(0.0, 0.0))
        self.pipeline.control(now, dt)
        snapshot = self.pipeline.snapshot
        if self.recorder is not None and snapshot is not None:
            self.recorder.cycle(snapshot, self.setup.bearings.last)  # queues only: never waits for the disk

    def _stop_robots(self, now: float) -> None:
        for robot in self.setup.robots:
            try:
                robot.send(Command.stop(now))
            except Exception as exc:  # already failing; the base's own watchdog is the last line of defence
                log.error("could not stop a robot after a control error: %s", exc)

    # ---- lifecycle

    def start(self) -> None:
        """JIT warm-up, then start the stage threads (physics first, so the world moves before it is sensed)."""
        warmup()
        spec = self.scene.planner
        self._t0 = self._clock()
        if self._recording is not None and self.recorder is None:
            self.recorder = self._recording(self)  # run time 0 of the recording is the runtime's
        clock = self.now
        wait = self._wait
        threads = []
        if self.setup.world is not None:
            threads.append(StageThread("physics", self.scene.simulation.physics_rate_hz, self._physics, clock,
                                       wait=wait))
        threads += [
            StageThread("sense", spec.control_rate_hz, self._sense, clock, wait=wait),
            StageThread("plan", spec.plan_rate_hz, self._plan, clock, phase=0.25, wait=wait),
            # Half a period after sensing, so control acts on a pose at most half a period old.
            StageThread("control", spec.control_rate_hz, self._control, clock, phase=0.5,
                        on_error=self._stop_robots, wait=wait),
        ]
        self.threads = threads
        for t in threads:
            t.start()
        self.started = True

    def stop(self) -> None:
        """Stop every thread, then stop and close the robots."""
        for t in self.threads:
            t.stop()
        for t in self.threads:
            t.join()
        self.started = False
        try:
            self._stop_robots(self.now())
        finally:
            try:
                self.setup.close()
            finally:
                if self.recorder is not None:
                    self.recorder.close("runtime stopped")

    def stats(self) -> dict[str, LoopStats]:
        return {t.name: t.stats() for t in self.threads}
