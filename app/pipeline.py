"""One pipeline for every clock: sensing, planning and control stages wired to a robot and an observation source.

``Pipeline`` owns the stages and the latest value of every stream (one writer each). Its ``sense``, ``plan`` and
``control`` methods are what a clock calls: the headless runner calls them in one loop on simulated time, the console
runtime calls each from its own thread on the wall clock. Nothing here sleeps or reads a clock except to time itself.

Safety, in the order ``control`` applies it every cycle:

1. the E-STOP latch (``app.estop.EStopLatch``, shared with whoever owns the pipeline) is read first: engaged means
   zero, whatever is queued;
2. a fault the robot reports (a bumper contact, a command it refused) engages the latch, so it holds like E-STOP;
3. a lost link ends tracking and teleop;
4. the controller's command is checked once more (finite, inside the base's limits) before ``robot.send``; a bad one
   is replaced by a stop, engages the latch and is reported.

Settings changes are validated where they are applied (``core.limits.apply_settings``, the same table the scene
loader uses): an invalid change set changes nothing and is reported. Every mode change, E-STOP and reset, settings
change (old -> new), refused command, link loss and fault goes to ``events`` (an ``app.events.EventLog``).
"""

from __future__ import annotations

import enum
import math
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from app.estop import EStopLatch, LatchState
from app.events import EventKind, EventLog
from app.health import HealthMonitor, frames_ok
from core.compose import Decision, Leaf
from core.controller import Controller, ControlOutput
from core.errors import ViewpointError
from core.estimator import TrackerConfig, TrackingEstimator
from core.health import UNMEASURED, Health, HealthLimits
from core.limits import apply_settings, margin_problem
from core.messages import Bearing, Command, Pose2D, TargetEstimate
from core.planner import Plan, Planner
from core.recovery import Aim, PlanTarget, plan_target
from core.scene import Ordering, PlannerSpec, Scene
from drivers.robot import Robot, RobotStatus, command_fault

#: Operator commands waiting for the control stage at most (a flood beyond this is dropped and reported; E-STOP
#: does not queue, it engages the latch).
INBOX_SIZE = 256


class BearingSource(Protocol):
    """Where bearings come from: simulated noisy true bearings, or cameras plus correspondence."""

    def step(self, robot_pose: Pose2D, now: float) -> tuple[Bearing | None, Bearing | None]: ...


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Everything a viewer needs about one moment, swapped atomically by the control stage.

    ``truth_subject`` is the simulated ground truth and ``true_speed`` the base's true speed (m/s), both None on
    hardware. ``aim`` is what the plan is for (the estimate, the stationary ray, or nothing while searching; None
    before the first sensing). ``occupied`` is the map the planner uses (bool (ny, nx), never written after it is
    published; an edit publishes a new array and bumps ``map_version``). ``estop`` says why the latch holds (None when
    released). ``health`` grades the age of every source, the link and the battery (``core.health``). Times in seconds,
    durations in ms.
    """

    stamp: float
    pose: Pose2D | None
    estimate: TargetEstimate | None
    plan: Plan | None
    decision: Decision | None
    command: Command
    tracking: bool
    teleop: bool
    estop: LatchState | None
    robot_status: RobotStatus
    settings: PlannerSpec
    occupied: np.ndarray
    map_version: int
    timings_ms: dict[str, float] = field(default_factory=dict)
    truth_subject: tuple[float, float] | None = None
    true_speed: float | None = None
    aim: PlanTarget | None = None
    health: Health = UNMEASURED

    @property
    def estopped(self) -> bool:
        return self.estop is not None


# Operator commands: small frozen messages that viser callbacks put on the queue; only the runtime applies them.


@dataclass(frozen=True, slots=True)
class SetTracking:
    on: bool


@dataclass(frozen=True, slots=True)
class EStop:
    pass


@dataclass(frozen=True, slots=True)
class ResetEStop:
    """Release the E-STOP latch. ``serial`` is the engagement the operator saw when pressing Reset (None: whatever
    holds it); an E-STOP pressed after that is not released by this reset (see ``app.estop``)."""

    serial: int | None = None


@dataclass(frozen=True, slots=True)
class ChangeSettings:
    """Replace planner settings (ordering, c, N, clearance, margin...): keyword -> value, as in ``PlannerSpec``."""

    changes: tuple[tuple[str, object], ...]


@dataclass(frozen=True, slots=True)
class EditCells:
    """Set (``occupied=True``) or clear obstacle cells ``(ix, iy)``."""

    cells: tuple[tuple[int, int], ...]
    occupied: bool


@dataclass(frozen=True, slots=True)
class Teleop:
    """Drive by hand at (v m/s, omega rad/s); a Teleop with both zero, or tracking, ends teleoperation."""

    v: float
    omega: float


OperatorCommand = SetTracking | EStop | ResetEStop | ChangeSettings | EditCells | Teleop


class Pipeline:
    """The stages of one robot, with the latest value of each stream."""

    def __init__(
        self,
        scene: Scene,
        robot: Robot,
        bearings: BearingSource,
        truth: Callable[[], tuple[float, float]] | None = None,
        on_map_changed: Callable[[np.ndarray], None] | None = None,
        tracking: bool = True,
        latch: EStopLatch | None = None,
        events: EventLog | None = None,
        true_speed: Callable[[], float] | None = None,
        health_limits: HealthLimits | None = None,
    ):
        self.scene = scene
        self.robot = robot
        self.bearings = bearings
        self.truth = truth
        self.true_speed = true_speed
        self.on_map_changed = on_map_changed
        self.planner = Planner(scene)
        self.controller = Controller(scene)
        self.estimator = TrackingEstimator(scene.grid, TrackerConfig(person_radius=scene.subject.radius))
        self.settings = scene.planner
        self.occupied = scene.obstacle_mask()
        self.map_version = 0
        self.tracking = tracking
        self.latch = latch if latch is not None else EStopLatch()
        self.events = events if events is not None else EventLog(None)
        self.teleop: Teleop | None = None
        self.commands: queue.Queue[OperatorCommand] = queue.Queue(maxsize=INBOX_SIZE)
        self._link_ok = True
        self._fault = ""
        # Latest values, one writer each: sense -> pose/estimate, plan -> plan, control -> output/snapshot.
        self.pose: Pose2D | None = robot.pose()
        self.estimate: TargetEstimate | None = None
        self.aim: PlanTarget | None = None  # sense -> plan: what to plan for (None before the first sensing)
        self.holding = False  # sense -> control: hold still, nobody sees the target
        self.latest_plan: Plan | None = None
        self.output: ControlOutput | None = None
        self.snapshot: Snapshot | None = None
        self.timings_ms: dict[str, float] = {}
        self.health = HealthMonitor(health_limits)

    # ---- operator commands (drained by the control stage, so there is one writer of the state they change)

    @property
    def estopped(self) -> bool:
        return self.latch.engaged

    def submit(self, command: OperatorCommand) -> bool:
        """Queue an operator command; safe from any thread (viser callbacks call this and nothing else).

        E-STOP does not queue: it engages the latch at once. Returns False (and reports it) when the inbox is full.
        """
        if isinstance(command, EStop):
            self.estop("E-STOP pressed", "operator")
            return True
        try:
            self.commands.put_nowait(command)
        except queue.Full:
            self.events.record(EventKind.REFUSED, f"command inbox full: dropped {type(command).__name__}")
            return False
        return True

    def estop(self, reason: str, source: str) -> None:
        """Engage the latch (any thread); the next control cycle commands zero."""
        if self.latch.engage(reason, source):
            self.events.record(EventKind.ESTOP, reason, source=source)

    def _set_mode(self, tracking: bool, teleop: Teleop | None, why: str) -> None:
        before = self._mode()
        self.tracking, self.teleop = tracking, teleop
        after = self._mode()
        if after != before:
            self.events.record(EventKind.MODE, f"{before} -> {after}: {why}", before=before, after=after)

    def _mode(self) -> str:
        return "teleop" if self.teleop is not None else "tracking" if self.tracking else "idle"

    def _apply(self, cmd: OperatorCommand, now: float) -> None:
        if isinstance(cmd, ResetEStop):
            held = self.latch.reset(cmd.serial)
            if held is None and self.latch.engaged:
                self.events.record(EventKind.REFUSED, "reset ignored: E-STOP was pressed again after Reset")
                return
            self.robot.clear_fault()
            self._fault = ""
            self.controller.reset(now)
            if held is not None:
                self.events.record(EventKind.RESET, f"E-STOP reset (was: {held.reason})", was=held.reason)
        elif isinstance(cmd, SetTracking):
            if cmd.on and self.latch.engaged:
                self.events.record(EventKind.REFUSED, "start tracking refused: E-STOP is engaged")
                return
            if cmd.on and not self.tracking:
                self.controller.reset(now)  # start from rest; stopping keeps the history so the base decelerates
            self._set_mode(cmd.on, None, "operator")
        elif isinstance(cmd, ChangeSettings):
            try:
                settings = apply_settings(self.settings, dict(cmd.changes))
            except ViewpointError as exc:
                self.events.record(EventKind.REFUSED, f"settings change refused: {exc}")
                return
            problem = margin_problem(settings.visibility_margin, self.scene.grid.resolution)
            if problem is not None:
                self.events.record(EventKind.REFUSED, f"settings change refused: visibility_margin: {problem}")
                return
            changed = {k: (getattr(self.settings, k), getattr(settings, k)) for k, _ in cmd.changes
                       if getattr(self.settings, k) != getattr(settings, k)}
            self.settings = settings
            for key, (old, new) in changed.items():
                self.events.record(EventKind.SETTINGS, f"{key}: {old} -> {new}", key=key, old=old, new=new)
        elif isinstance(cmd, EditCells):
            occupied = self.occupied.copy()
            for ix, iy in cmd.cells:
                if 0 <= iy < occupied.shape[0] and 0 <= ix < occupied.shape[1]:
                    occupied[iy, ix] = cmd.occupied
            self.occupied = occupied
            self.map_version += 1
            self.events.record(EventKind.OPERATOR, f"map edit: {'added' if cmd.occupied else 'cleared'} "
                               f"{len(cmd.cells)} cells", cells=len(cmd.cells), occupied=cmd.occupied)
            if self.on_map_changed is not None:
                self.on_map_changed(occupied)
        elif isinstance(cmd, Teleop):
            moving = (cmd.v, cmd.omega) != (0.0, 0.0)
            if moving and self.latch.engaged:
                return  # hand drive while E-stopped: nothing moves (the panel says why)
            if moving and command_fault(Command(cmd.v, cmd.omega, now), self.controller.limits.max_speed,
                                        self.controller.limits.max_turn_rate) is not None:
                self.events.record(EventKind.REFUSED, f"teleop refused: v={cmd.v} omega={cmd.omega}")
                return
            self._set_mode(False if moving else self.tracking, cmd if moving else None, "hand drive")

    def drain(self, now: float) -> None:
        for _ in range(INBOX_SIZE):  # bounded: a flood cannot keep one control cycle draining
            try:
                cmd = self.commands.get_nowait()
            except queue.Empty:
                return
            self._apply(cmd, now)

    # ---- stages

    def sense(self, now: float) -> TargetEstimate | None:
        """This cycle's target estimate (also kept as ``estimate``); None until the robot has reported a pose."""
        t0 = time.perf_counter()
        pose = self.robot.pose()
        if pose is not None:
            self.pose = pose
        estimate = self.estimate
        if self.pose is not None:
            stationary, mobile = self.bearings.step(self.pose, now)
            estimate = self.estimator.step(stationary, mobile, now, self.occupied)
            self.estimate = estimate
            # Neither bearing (nobody sees the target, or a camera is down), or a fix past the filter's horizon: hold
            # still until it is found again. With only the stationary bearing the plan is for the part of its ray
            # the robot cannot see, which is how it regains sight (see core.recovery).
            self.aim = plan_target(self.scene.grid, self.occupied, estimate, stationary, mobile,
                                   (self.pose.x, self.pose.y), self.estimator.config.horizon, self.aim,
                                   seeks_sight=self.settings.ordering is not Ordering.PRECISION_ONLY,
                                   person_radius=self.scene.subject.radius)
            self.holding = self.aim.aim is Aim.SEARCHING
            self.health.sensed(now, frames_ok(self.bearings), estimate, tracking=self.tracking,
                               planning=self.aim.target is not None)
        self.timings_ms["sense"] = (time.perf_counter() - t0) * 1e3
        return estimate

    def plan(self, now: float) -> Plan | None:
        aim, pose = self.aim, self.pose
        if aim is None or aim.target is None or pose is None:
            return self.latest_plan
        t0 = time.perf_counter()
        plan = self.planner.step(aim.target, (pose.x, pose.y), self.occupied, self.settings, now,
                                 visible_region=np.array(aim.region).reshape(-1, 2))
        self.timings_ms["plan"] = (time.perf_counter() - t0) * 1e3
        self.latest_plan = plan
        return plan

    def _watch_robot(self, status: RobotStatus) -> None:
        """Link loss ends autonomy and hand drive; a fault the robot latched (bumper, refused command) engages
        E-STOP."""
        if status.link_ok != self._link_ok:
            self._link_ok = status.link_ok
            self.events.record(EventKind.LINK, "link back" if status.link_ok else f"LINK LOST: {status.message}",
                               ok=status.link_ok)
        if not status.link_ok and (self.tracking or self.teleop is not None):
            # When the link comes back the base must not drive off on its own.
            self._set_mode(False, None, "link lost")
        if status.fault and status.fault != self._fault:
            self._fault = status.fault
            self.events.record(EventKind.FAULT, f"robot fault: {status.fault}")
            self.estop(f"robot fault: {status.fault}", "robot")

    def control(self, now: float, dt: float) -> ControlOutput:
        t0 = time.perf_counter()
        self.drain(now)
        pose = self.pose
        status = self.robot.status()
        self._watch_robot(status)
        if self.latch.engaged or pose is None:
            # E-STOP bypasses the rate limits: zero now, and forget the motion history.
            if self.tracking or self.teleop is not None:
                self._set_mode(False, None, "E-STOP" if self.latch.engaged else "no pose")
            self.controller.reset(now)
            output = ControlOutput(Command.stop(now), _hold(Leaf.HOLD))
        elif self.teleop is not None:
            cmd = Command(self.teleop.v, self.teleop.omega, now)
            self.controller.previous = cmd
            output = ControlOutput(cmd, _hold(Leaf.HOLD))
        elif not self.tracking:
            # Stopping from tracking decelerates within the base's limits.
            output = ControlOutput(self.controller.step(None, pose, self.settings.c, now, dt).command, _hold(Leaf.HOLD))
        else:
            plan = None if self.holding else self.latest_plan
            output = self.controller.step(plan, pose, self.settings.c, now, dt)
        fault = command_fault(output.command, self.controller.limits.max_speed, self.controller.limits.max_turn_rate)
        if fault is not None:
            # The last check before the robot: whatever produced it, a bad command never leaves the pipeline.
            self.events.record(EventKind.FAULT, f"command refused before sending: {fault}")
            self.estop(f"command refused: {fault}", "pipeline")
            self.controller.reset(now)
            output = ControlOutput(Command.stop(now), _hold(Leaf.HOLD))
        if output.decision.leaf is Leaf.FAULT:
            self.events.record(EventKind.FAULT, f"controller fault: {output.decision.reason}")
        self.robot.send(output.command)
        self.output = output
        self.timings_ms["control"] = (time.perf_counter() - t0) * 1e3
        self.snapshot = Snapshot(
            stamp=now,
            pose=pose,
            estimate=self.estimate,
            plan=self.latest_plan,
            decision=output.decision,
            command=output.command,
            tracking=self.tracking,
            teleop=self.teleop is not None,
            estop=self.latch.state,
            robot_status=status,
            settings=self.settings,
            occupied=self.occupied,
            map_version=self.map_version,
            timings_ms=dict(self.timings_ms),
            truth_subject=self.truth() if self.truth is not None else None,
            true_speed=self.true_speed() if self.true_speed is not None else None,
            aim=self.aim,
            health=self.health.measure(now, status, self.latest_plan),
        )
        return output


class Stillness(enum.Enum):
    """Why the robot stands still, for the operator."""

    ESTOPPED = "E-stopped"
    NOT_TRACKING = "not tracking"
    SEARCHING = "no target: searching"
    NO_GOAL = "no reachable goal"
    CONVERGED = "converged"
    SAFETY = "blocked by the safety layer"


_NO_GOAL = {Leaf.BLOCKED, Leaf.DOMINANT_BLOCKED, Leaf.SUBORDINATE_BLOCKED}
_CONVERGED = {Leaf.CONVERGED, Leaf.BOTH_CONVERGED}


def why_still(snap: Snapshot) -> Stillness | None:
    """Why the robot of ``snap`` does not move, or None when it is commanded to.

    A moving leaf (or teleop) whose command is zero was stopped by the limits or a refusal: the safety layer.
    """
    if snap.estopped:
        return Stillness.ESTOPPED
    if snap.command.v != 0.0 or snap.command.omega != 0.0:
        return None
    if snap.teleop:
        return Stillness.SAFETY
    if not snap.tracking:
        return Stillness.NOT_TRACKING
    leaf = snap.decision.leaf if snap.decision is not None else Leaf.NO_TARGET
    if leaf is Leaf.NO_TARGET:
        return Stillness.SEARCHING
    if leaf in _NO_GOAL:
        return Stillness.NO_GOAL
    if leaf in _CONVERGED:
        return Stillness.CONVERGED
    return Stillness.SAFETY


def _hold(leaf: Leaf) -> Decision:
    return Decision(leaf, (0.0, 0.0), None, math.nan, "")
