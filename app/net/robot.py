"""The robot node (``viewpoint node robot``) and its twin in the pipeline, :class:`RemoteRobot`.

The node owns a base from ``drivers`` (the simulated base by default, the rig's rFLEX otherwise). It takes orders
from ``robot/<name>/command``, publishes ``robot/<name>/odometry`` at :data:`ODOMETRY_HZ`, ``robot/<name>/status``
at :data:`STATUS_HZ` and a heartbeat on ``robot/<name>/alive``.

Watchdog: the serial driver's rule, over the network. Orders are timed by when they arrive (the node's clock); once
no valid order has arrived for :data:`WATCHDOG_S` the node sends the base a stop, once, and reports
``watchdog=True`` until the next valid order. Invalid orders (anything the envelope refuses) do not feed it. The
node follows one commander at a time: the sender of the last valid order; while that commander's orders are
fresh, another sender's are refused (counted as ``"other commander"``), so two consoles cannot take turns at the
wheel; once the watchdog has fired, any sender of the site may take over.

:class:`RemoteRobot` is a ``drivers.robot.Robot``: ``send`` publishes the order (stamped with the wall clock),
``pose`` is the last odometry, ``status`` the last report, with ``link_ok`` False once no report has arrived for
:data:`LINK_TIMEOUT_S` (the pipeline then ends tracking and holds, as on a lost serial link).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Protocol

from app.net.envelope import Message
from app.net.keys import Kind, Topic, key
from app.net.messages import Alive, Odometry, RobotOrder, RobotReport
from core.messages import Command, Pose2D
from drivers.robot import Robot, RobotStatus
from drivers.sim.world import SimWorld

log = logging.getLogger("viewpoint.net")

#: A robot node stops its base once no valid order has arrived for this long (s): the serial driver's rule.
WATCHDOG_S = 0.5
#: Odometry, status and heartbeat rates of a robot node (Hz), and how often its loop runs.
ODOMETRY_HZ = 20.0
STATUS_HZ = 10.0
ALIVE_HZ = 2.0
TICK_HZ = 50.0
#: The pipeline's twin counts the link lost once no status has arrived for this long (s); shown within 1 s.
LINK_TIMEOUT_S = 0.5
#: A pose or origin from the network farther than this from the world origin (m, either axis) is refused: no map
#: is that large, and the grid's cell arithmetic overflows long before a finite float does.
MAX_COORDINATE_M = 1e6


def plausible(x: float, y: float) -> bool:
    """Whether a position (world m) from another node is within :data:`MAX_COORDINATE_M` on both axes."""
    return abs(x) <= MAX_COORDINATE_M and abs(y) <= MAX_COORDINATE_M


class Transport(Protocol):
    """What nodes and twins need of a bus (``app.net.session.Bus``; tests use an in-memory one)."""

    site: str

    @property
    def rejected(self) -> Counter[str]:
        """What the bus refused, counted by reason."""
        ...

    def publish(self, key_expr: str, hint: Any, value: Any, stamp: float | None = None) -> None: ...

    def subscribe(self, key_expr: str, hint: Any, callback: Callable[[Message], None]) -> Callable[[], None]:
        """Deliver the messages of ``key_expr`` that open; returns the function that ends the subscription."""
        ...

    def close(self) -> None: ...


class Every:
    """True once per ``period`` (s) of the caller's clock: the node's publishing schedule."""

    def __init__(self, rate_hz: float) -> None:
        self.period = 1.0 / rate_hz
        self._next = -math.inf

    def due(self, now: float) -> bool:
        if now < self._next:
            return False
        # On schedule; after a stall (or at the first call) the next one is a period from now, not due at once.
        self._next = self._next + self.period if self._next + self.period > now else now + self.period
        return True


class RobotNode:
    """One robot on the bus (see the module doc). Call :meth:`tick` at :data:`TICK_HZ` (``run`` does).

    ``world`` is the simulated world the base drives in (None on hardware); it is stepped to ``clock() -
    sim_epoch`` every tick, so simulated time is the shared simulation clock of every node. ``clock`` is the wall
    clock (UNIX s).
    """

    def __init__(self, bus: Transport, name: str, robot: Robot, *, scene: str, world: SimWorld | None = None,
                 sim_epoch: float | None = None, clock: Callable[[], float] = time.time) -> None:
        self.bus = bus
        self.name = name
        self.robot = robot
        self.world = world
        self.scene = scene
        self.sim_epoch = sim_epoch
        self._clock = clock
        self._lock = threading.Lock()
        self._last_order = -math.inf  # node clock (s) of the last valid order
        self.commander = ""
        self.watchdog = True  # holding: no commander yet
        self.refused: dict[str, int] = {}
        self._schedules = {topic: Every(hz) for topic, hz in
                           ((Topic.ODOMETRY, ODOMETRY_HZ), (Topic.STATUS, STATUS_HZ), (Topic.ALIVE, ALIVE_HZ))}
        self._keys = {topic: key(bus.site, Kind.ROBOT, name, topic) for topic in Topic}
        if world is not None:
            world.t = self._sim_time(clock())
        bus.subscribe(self._keys[Topic.COMMAND], RobotOrder, self._on_order)

    def _sim_time(self, now: float) -> float:
        return now - (self.sim_epoch or 0.0)

    def _robot_time(self, now: float) -> float:
        """A command's stamp on the base's clock: the simulated world's time, or the wall clock on hardware."""
        return self.world.t if self.world is not None else now

    def _on_order(self, message: Message) -> None:
        order: RobotOrder = message.body
        now = self._clock()
        with self._lock:
            if message.sender != self.commander and self.commander and now - self._last_order <= WATCHDOG_S:
                self.refused["other commander"] = self.refused.get("other commander", 0) + 1
                return
            if self.watchdog or message.sender != self.commander:
                log.info("robot %s: orders from %s", self.name, message.sender)
            self.commander = message.sender
            self._last_order = now
            self.watchdog = False
            if order.clear_fault:
                self.robot.clear_fault()
            self.robot.send(Command(order.command.v, order.command.omega, self._robot_time(now)))

    def tick(self) -> None:
        """Step the simulated world to now, apply the watchdog, publish what is due."""
        now = self._clock()
        with self._lock:
            if self.world is not None:
                target = self._sim_time(now)
                steps = 0
                dt = 1.0 / self.world.scene.simulation.physics_rate_hz
                while self.world.t + 1e-9 < target and steps < 50:
                    self.world.step(min(dt, target - self.world.t))
                    steps += 1
                if target - self.world.t > 1.0:
                    self.world.t = target  # a stall: jump rather than replay seconds of physics
            if not self.watchdog and now - self._last_order > WATCHDOG_S:
                self.watchdog = True
                self.robot.send(Command.stop(self._robot_time(now)))
                log.warning("robot %s: no valid order for %.1f s from %s: base stopped", self.name, WATCHDOG_S,
                            self.commander)
            pose, status, watchdog, commander = self.robot.pose(), self.robot.status(), self.watchdog, self.commander
        if pose is not None and self._schedules[Topic.ODOMETRY].due(now):
            self.bus.publish(self._keys[Topic.ODOMETRY], Odometry, Odometry(pose, now), now)
        if self._schedules[Topic.STATUS].due(now):
            if watchdog:
                held = "no commander" if not commander else f"watchdog: no order from {commander}: base stopped"
                status = replace(status, message=f"{held}; {status.message}" if status.message else held)
            self.bus.publish(self._keys[Topic.STATUS], RobotReport, RobotReport(status, watchdog, commander), now)
        if self._schedules[Topic.ALIVE].due(now):
            self.bus.publish(self._keys[Topic.ALIVE], Alive, Alive(Kind.ROBOT.value, self.scene, self.sim_epoch), now)

    def run(self, stop: threading.Event) -> None:
        """Tick at :data:`TICK_HZ` until ``stop`` is set, then stop the base (the caller closes it)."""
        period = 1.0 / TICK_HZ
        try:
            while not stop.is_set():
                self.tick()
                stop.wait(period)
        finally:
            with self._lock:
                self.robot.send(Command.stop(self._robot_time(self._clock())))


class RemoteRobot:
    """A robot node, behind the ``drivers.robot.Robot`` protocol (see the module doc). ``clock``: wall, UNIX s."""

    def __init__(self, bus: Transport, name: str, clock: Callable[[], float] = time.time) -> None:
        self.bus = bus
        self.name = name
        self._clock = clock
        self._odometry: Odometry | None = None
        self._report: RobotReport | None = None
        self._report_at = -math.inf  # when the last report arrived (s, own clock)
        self._clear = False
        self.implausible = 0  # odometry refused for a pose off any map
        self._started = clock()
        self._command_key = key(bus.site, Kind.ROBOT, name, Topic.COMMAND)
        self._subscriptions = (
            bus.subscribe(key(bus.site, Kind.ROBOT, name, Topic.ODOMETRY), Odometry, self._on_odometry),
            bus.subscribe(key(bus.site, Kind.ROBOT, name, Topic.STATUS), RobotReport, self._on_status),
        )

    def _on_odometry(self, message: Message) -> None:
        odometry: Odometry = message.body
        if not plausible(odometry.pose.x, odometry.pose.y):
            self.implausible += 1
            return
        if self._odometry is None or odometry.stamp > self._odometry.stamp:
            self._odometry = odometry  # one reference swap: readers see the old or the new, whole

    def _on_status(self, message: Message) -> None:
        self._report = message.body
        self._report_at = self._clock()

    def send(self, command: Command) -> None:
        clear, self._clear = self._clear, False
        now = self._clock()
        self.bus.publish(self._command_key, RobotOrder, RobotOrder(Command(command.v, command.omega, now), clear), now)

    def pose(self) -> Pose2D | None:
        odometry = self._odometry
        return None if odometry is None else odometry.pose

    def odometry(self) -> Odometry | None:
        """The last odometry with its stamp (UNIX s), for a camera node that must place the mobile camera."""
        return self._odometry

    def status(self) -> RobotStatus:
        now = self._clock()
        report, odometry = self._report, self._odometry
        odometry_age = now - (odometry.stamp if odometry is not None else self._started)
        age = now - self._report_at
        if report is None or age > LINK_TIMEOUT_S:
            since = "never heard" if report is None else f"no status for {age:.1f} s"
            return RobotStatus(link_ok=False, message=f"robot node {self.name}: {since}",
                               odometry_age_s=max(odometry_age, 0.0))
        return replace(report.status, message=f"robot node {self.name}: {report.status.message}",
                       odometry_age_s=max(odometry_age, 0.0))

    def clear_fault(self) -> None:
        """The reset goes with the next order (the pipeline sends one every control cycle)."""
        self._clear = True

    def close(self) -> None:
        """Send a stop and end the subscriptions; the bus is the set-up's to close (the node's watchdog stops the
        base anyway)."""
        self.send(Command.stop(self._clock()))
        for unsubscribe in self._subscriptions:
            unsubscribe()
