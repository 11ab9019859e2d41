"""The one factory for robots: the simulated base, the simulated rFLEX base on a pty, and the real rFLEX from a rig.

Robot kinds (``ROBOT_KINDS``):

* ``"sim"``: :class:`drivers.sim.robot.SimRobot`, commands straight into the :class:`SimWorld`, perfect odometry.
* ``"sim-rflex"``: a :class:`SimRflexBase` on a pseudo-terminal and the real :class:`RflexRobot` driver on its path.
  Commands go out as rFLEX frames over pyserial; the simulated base integrates them (its acceleration fields, its
  failsafe, its brake) and streams the counters back; the pipeline gets the driver's integrated odometry. The base
  *is* the world's robot: :class:`SimRflexWorld` mirrors the base's true pose instead of integrating commands, and
  the base asks the world before every step whether it would hit something (walls, map edits, the person), so
  contact is enforced where the motion happens and counted by the world as before.

Clocks. The pty, the base's thread and the driver's reader and watchdog run on the wall clock (timeouts, back-off,
write pacing, the 0.5 s watchdog), so a sim-rflex run is paced to real time: :func:`pacer` gives the headless loop
a function to call with its simulated time at every physics step, which sleeps until the wall clock catches up
(and is a no-op for ``"sim"``, which stays faster than real time and deterministic for a seed). A shared
time-scaled clock was rejected: every wait in the driver, the base and pyserial would have to be scaled, and the
timings worth testing (watchdog, LINK LOST, reconnect) would be tested in a regime the robot never runs in.
sim-rflex is therefore not deterministic for a seed; the run criteria are the same as for ``"sim"``.

Wiring: ``world = make_world(kind, scene)``, ``robot, close = make_robot(kind, world, seed=seed)``,
``pace = pacer(kind)`` and ``pace(now)`` once per physics step; ``close()`` when done (also done by
``robot.close()``).
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from core.errors import LinkError, ViewpointError
from core.messages import Command, Pose2D
from core.rflex_config import ATRV_MINI, RflexConfig
from core.rig import Rig
from core.scene import Scene
from drivers.rflex.driver import RflexRobot
from drivers.rflex.sim_base import FaultConfig, SimRflexBase
from drivers.robot import Robot, RobotStatus
from drivers.sim.robot import SimRobot
from drivers.sim.world import SimWorld


class RobotKind(enum.StrEnum):
    """The simulated robots, as ``--robot`` spells them (the real base comes from a rig file, ``--rig``)."""

    SIM = "sim"
    SIM_RFLEX = "sim-rflex"

    @classmethod
    def parse(cls, value: str | RobotKind) -> RobotKind:
        """The kind a name stands for; a one-line ViewpointError naming the kinds for anything else."""
        if isinstance(value, cls):
            return value
        try:
            return cls(value)
        except ValueError:
            raise ViewpointError(
                f"--robot {str(value)[:40]}: unknown (one of: {', '.join(k.value for k in cls)})"
            ) from None


#: The robot kinds' names, for ``--robot`` choices.
ROBOT_KINDS: tuple[str, ...] = tuple(k.value for k in RobotKind)

#: How long ``make_robot("sim-rflex")`` waits for the driver's link and first odometry (s).
STARTUP_TIMEOUT_S = 3.0


def sim_config(scene: Scene, base: RflexConfig = ATRV_MINI) -> RflexConfig:
    """An rFLEX config whose simulated base moves like the scene's robot (limits, accelerations, footprint).

    The driver sends ``trans_acc_mps2`` and ``rot_acc_ticks`` in every velocity packet and the simulated base ramps
    with them, so they are the scene's accelerations; the speed clamps are the scene's limits.
    """
    r = scene.robot
    return replace(base, trans_acc_mps2=r.max_accel, rot_acc_ticks=round(r.max_turn_accel * base.ticks_per_rad),
                   max_v_mps=r.max_speed, max_omega_rps=r.max_turn_rate, length_m=r.footprint[0],
                   width_m=r.footprint[1])


def robot_from_rig(rig: Rig, *, initial_pose: Pose2D | None = None, **options: Any) -> RflexRobot:
    """The real base: an :class:`RflexRobot` on the rig's serial port with the rig's constants.

    ``initial_pose`` (world m, rad) is where odometry starts; by default the rig scene's robot start. ``options``
    go to :class:`RflexRobot` (timeouts, rates). Raises :class:`LinkError` (one line) if the port cannot be opened.
    """
    if initial_pose is None:
        r = rig.scene.robot
        initial_pose = Pose2D(r.start[0], r.start[1], r.yaw)
    return RflexRobot(rig.port, rig.robot, initial_pose=initial_pose, **options)


class WorldContact:
    """The simulated base's bumper: is a step (true pose before -> after) blocked by the world? Same rule as SimWorld.

    A move is blocked when it ends in contact (clearance <= 0) without increasing the clearance, so the base may
    always back away. The exact clearance costs about 0.6 ms and the base steps every 5 ms, so it is only computed
    when a lower bound says contact is possible: the last exact clearance minus how far the footprint and the
    person can have moved since (clearance is 1-Lipschitz in the footprint's motion). Runs on the base's thread.
    """

    #: Recompute the exact clearance once the lower bound falls below this (m).
    MARGIN_M = 0.05

    def __init__(self, world: SimWorld, clock: Callable[[], float] = time.monotonic) -> None:
        self.world = world
        self._clock = clock
        self._half_diagonal = 0.5 * math.hypot(*world.scene.robot.footprint)
        self._subject_speed = world.scene.subject.speed
        self._bound = -math.inf  # lower bound on the current clearance (m), valid for _occupied
        self._checked_at = clock()
        self._occupied = world.occupied
        self.exact_checks = 0

    def __call__(self, before: Pose2D, after: Pose2D) -> bool:
        now = self._clock()
        travel = math.hypot(after.x - before.x, after.y - before.y) + abs(after.yaw - before.yaw) * self._half_diagonal
        person = self._subject_speed * (now - self._checked_at)
        if self.world.occupied is self._occupied and self._bound - travel - person > self.MARGIN_M:
            self._bound -= travel + person
            self._checked_at = now
            return False
        self.exact_checks += 1
        self._occupied = self.world.occupied  # a map edit replaces the array: start over from exact values
        clear_before, clear_after = self.world.clearance(before), self.world.clearance(after)
        blocked = clear_after <= 0.0 and clear_after <= clear_before
        self._bound = clear_before if blocked else clear_after
        self._checked_at = now
        return blocked


class SimRflexWorld(SimWorld):
    """A :class:`SimWorld` whose robot is a simulated rFLEX base: ``step`` mirrors the base's true pose.

    Until a base is attached (``make_robot("sim-rflex", world)``) it behaves like a plain SimWorld. Afterwards the
    base integrates the motion on its own thread and refuses steps into contact (:class:`WorldContact`); ``step``
    advances the world's time (the subject's walk), copies the base's pose and velocities, and reports contact the
    way SimWorld does: a step is ``bumped`` when the base refused a move since the last step or the footprint is
    touching something (e.g. the person walked into it).
    """

    def __init__(self, scene: Scene) -> None:
        super().__init__(scene)
        self.base: SimRflexBase | None = None
        self._refused = 0

    def attach(self, base: SimRflexBase) -> None:
        """Make ``base`` the world's robot (its pose becomes the ground truth from now on)."""
        self.base = base
        self._refused = base.bumps()

    def step(self, dt: float) -> None:
        """Advance the world by ``dt`` (s) and take the robot's ground truth from the base."""
        if self.base is None:
            super().step(dt)
            return
        self.t += dt
        self.pose = self.base.true_pose()
        self.v, self.omega = self.base.velocity()
        refused = self.base.bumps()
        self._clearance = self.clearance()
        self._bumped = refused > self._refused or self._clearance <= 0.0
        self._refused = refused
        self.bumps += int(self._bumped)


class SimRflexRobot:
    """The :class:`Robot` of kind ``"sim-rflex"``: the :class:`RflexRobot` driver, plus the simulated base it owns.

    Everything the pipeline sees comes through the driver (odometry, LINK LOST, battery, brake); ``base`` is the
    simulation's side for tests (faults, unplug, ground truth). :meth:`close` shuts the driver down (zero, brake,
    streams off) and then stops the base and removes its pty.
    """

    def __init__(self, driver: RflexRobot, base: SimRflexBase, world: SimRflexWorld) -> None:
        self.driver = driver
        self.base = base
        self.world = world
        self._closed = False

    def send(self, command: Command) -> None:
        self.driver.send(command)

    def pose(self) -> Pose2D | None:
        return self.driver.pose()

    def status(self) -> RobotStatus:
        return self.driver.status()

    def clear_fault(self) -> None:
        self.driver.clear_fault()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.driver.close()
        finally:
            self.world.base = None  # the world's robot stays where the base left it
            self.base.stop()


def make_world(kind: RobotKind | str, scene: Scene) -> SimWorld:
    """The simulated world for robot ``kind``: a :class:`SimRflexWorld` for ``"sim-rflex"``, else a SimWorld."""
    return SimRflexWorld(scene) if RobotKind.parse(kind) is RobotKind.SIM_RFLEX else SimWorld(scene)


def make_robot(kind: RobotKind | str, world: SimWorld, *, seed: int, faults: FaultConfig | None = None,
               **driver_options: Any) -> tuple[Robot, Callable[[], None]]:
    """A robot of ``kind`` on ``world`` and the function that shuts it down (the same as ``robot.close``).

    ``"sim-rflex"`` needs ``world`` from :func:`make_world` (a :class:`SimRflexWorld`). Its base starts at the
    world's robot pose, moves like the scene's robot (:func:`sim_config`), injects ``faults`` on the base -> host
    stream (deterministic for ``seed`` given the same frames), and the driver's odometry starts at the same pose, so
    odometry is in the world frame. Returns once the link is up and both axes have reported. ``driver_options`` go
    to :class:`RflexRobot`. Raises :class:`LinkError` if the link does not come up within ``STARTUP_TIMEOUT_S``.
    """
    if RobotKind.parse(kind) is RobotKind.SIM:
        sim = SimRobot(world)
        return sim, sim.close
    if not isinstance(world, SimRflexWorld):
        raise TypeError("make_robot('sim-rflex', world) needs world = make_world('sim-rflex', scene)")
    config = sim_config(world.scene)
    # No link_path: the base makes its pty symlink in a temporary folder of its own and removes it on stop().
    base = SimRflexBase(config, seed=seed, faults=faults or FaultConfig(), initial_pose=world.pose,
                        contact=WorldContact(world))
    try:
        base.start()
        world.attach(base)
        driver = RflexRobot(base.path, config, initial_pose=world.pose, **driver_options)
    except BaseException:
        world.base = None
        base.stop()
        raise
    robot = SimRflexRobot(driver, base, world)
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while driver.pose() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    if driver.pose() is None:
        message = driver.status().message
        robot.close()
        raise LinkError(f"sim-rflex: no odometry from the simulated base within {STARTUP_TIMEOUT_S:g} s ({message})")
    return robot, robot.close


class RealTimePacer:
    """Call with a simulated time (s) to sleep until that much wall time has passed since the first call.

    ``max_lag_s`` is how far the caller ever fell behind the wall clock (a slow cycle); the loop then runs
    without sleeping until it has caught up. ``clock`` and ``sleep`` are the wall clock's (injectable, so a test
    runs on a fake one).
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self._clock = clock
        self._sleep = sleep
        self._origin: float | None = None
        self.max_lag_s = 0.0

    def __call__(self, now: float) -> None:
        wall = self._clock()
        if self._origin is None:
            self._origin = wall - now
        delay = self._origin + now - wall
        if delay > 0.0:
            self._sleep(delay)
        else:
            self.max_lag_s = max(self.max_lag_s, -delay)


def pacer(kind: RobotKind | str) -> Callable[[float], None]:
    """What the headless loop calls with its simulated time at each physics step: real time for ``"sim-rflex"``."""
    return RealTimePacer() if RobotKind.parse(kind) is RobotKind.SIM_RFLEX else _no_pacing


def _no_pacing(now: float) -> None:
    """The simulated robot runs on the simulated clock alone: as fast as the loop goes."""
