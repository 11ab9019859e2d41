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

Many observers. A scene's every stationary camera and robot runs here: the robots are ``robots`` (the first is
``robot``), sensed, planned and commanded together. With one stationary camera and one robot the bearings are the
paper's pair (``BearingSource.step``, triangulated by ``TrackingEstimator.step``); otherwise every observer's
(``ObserverSource.observe_all``) is fused (``TrackingEstimator.step_all``). Planning is one ``core.team.TeamPlanner``
round (the single robot's ``Planner`` exactly for the pair) and control one ``core.team.TeamController`` cycle (each
robot's ``Controller``, then the separation guard). The latch, the mode and the settings are the team's: E-STOP,
a fault or a refused command of any robot stops every robot; a lost link on any robot ends tracking; hand drive
(``Teleop``) drives the first robot, the others decelerate to a stop as when not tracking. The first robot's
values stay in the snapshot's single-robot fields (``pose``, ``plan``, ``command``...); ``Snapshot.observers``
and ``Snapshot.robots`` hold every observer and every robot.

Settings changes are validated where they are applied (``core.limits.apply_settings``, the same table the scene
loader uses): an invalid change set changes nothing and is reported. Every mode change, E-STOP and reset, settings
change (old -> new), refused command, link loss and fault goes to ``events`` (an ``app.events.EventLog``).
"""

from __future__ import annotations

import enum
import math
import queue
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from app.estop import EStopLatch, LatchState
from app.events import EventKind, EventLog
from app.health import HealthMonitor, frames_ok
from core.compose import Decision, Leaf
from core.controller import Controller, ControlOutput
from core.errors import ViewpointError
from core.estimator import TrackerConfig, TrackingEstimator
from core.fusion import information_shares
from core.health import UNMEASURED, Health, HealthLimits
from core.limits import apply_settings, margin_problem
from core.messages import Bearing, Command, Pose2D, TargetEstimate
from core.planner import Plan
from core.recovery import Aim, PlanTarget, plan_target
from core.scene import Ordering, PlannerSpec, Scene
from core.team import TeamController, TeamPlan, TeamPlanner
from drivers.robot import Robot, RobotStatus, command_fault

#: Operator commands waiting for the control stage at most (a flood beyond this is dropped and reported; E-STOP
#: does not queue, it engages the latch).
INBOX_SIZE = 256


class BearingSource(Protocol):
    """Where bearings come from: simulated noisy true bearings, or cameras plus correspondence."""

    def step(self, robot_pose: Pose2D, now: float) -> tuple[Bearing | None, Bearing | None]: ...


@runtime_checkable
class ObserverSource(Protocol):
    """A bearing source for any number of observers (a scene with more than one stationary camera or robot)."""

    def observe_all(self, poses: Sequence[Pose2D], now: float) -> tuple[Bearing | None, ...]:
        """Every observer's bearing this cycle (None: it sees nothing): the stationary cameras', then the robots'
        from their reported ``poses`` (one per robot), in the scene's order."""
        ...


class ObserverKind(enum.Enum):
    CAMERA = "camera"  # a stationary camera
    ROBOT = "robot"  # a robot's camera


@dataclass(frozen=True, slots=True)
class ObserverState:
    """One observer at one moment, for the console and the recording.

    ``position`` (world m): a camera's mount, a robot's reported position (None before it has one). ``bearing``
    (world rad): this cycle's, None when it saw nothing. ``sigma`` (rad): its heading noise, as the fusion weighs it.
    ``share``: its share of the information of this cycle's bearings at the estimate
    (``core.fusion.information_shares``, in [0, 1], summing to 1; 0 for an observer without a bearing; None when
    the bearings give no fix or there is no estimate). ``view``: the key of its camera view in the vision stage's
    status (``"stationary"``, ``"mobile"``), None when it has no image (simulated bearings).
    """

    name: str
    kind: ObserverKind
    position: tuple[float, float] | None
    bearing: float | None
    sigma: float
    share: float | None
    view: str | None


@dataclass(frozen=True, slots=True)
class RobotState:
    """One robot's part of a control cycle: its reported ``pose``, the ``command`` sent and the ``decision`` that
    made it, its driver's ``status``, its ``viewpoint`` (world m: where its plan takes it, ``core.team
    .plan_viewpoint``; None before a plan) and ``guarded`` (why the separation guard stopped it; "" when it did not).
    """

    name: str
    pose: Pose2D | None
    command: Command
    decision: Decision
    status: RobotStatus
    viewpoint: tuple[float, float] | None
    guarded: str


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Everything a viewer needs about one moment, swapped atomically by the control stage.

    ``truth_subject`` is the simulated ground truth and ``true_speed`` the base's true speed (m/s), both None on
    hardware. ``aim`` is what the plan is for (the estimate, the stationary ray, or nothing while searching; None
    before the first sensing). ``occupied`` is the map the planner uses (bool (ny, nx), never written after it is
    published; an edit publishes a new array and bumps ``map_version``). ``estop`` says why the latch holds (None when
    released). ``health`` grades the age of every source, the link and the battery (``core.health``). Times in seconds,
    durations in ms. The single-robot fields are the first robot's; ``observers`` are every stationary camera and
    robot (cameras first, the scene's order) and ``robots`` every robot (empty in a recording made before they
    existed).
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
    observers: tuple[ObserverState, ...] = ()
    robots: tuple[RobotState, ...] = ()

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
    """Drive the first robot by hand at (v m/s, omega rad/s); a Teleop with both zero, or tracking, ends
    teleoperation."""

    v: float
    omega: float


OperatorCommand = SetTracking | EStop | ResetEStop | ChangeSettings | EditCells | Teleop


class Pipeline:
    """The stages of a scene's robots (one, or a team), with the latest value of each stream."""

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
        extra_robots: Sequence[Robot] = (),
        views: Sequence[str | None] = (),
    ):
        """``robot`` and ``extra_robots`` are the scene's robots in its order; ``views`` the camera-view key of each
        observer (``ObserverState.view``; empty: none has an image). A scene of more than one stationary camera or
        robot needs an ``ObserverSource``."""
        self.scene = scene
        self.robots = (robot, *extra_robots)
        if len(self.robots) != len(scene.robots):
            raise ValueError(f"Pipeline: {scene.name} has {len(scene.robots)} robots, given {len(self.robots)}")
        self.pair = len(scene.cameras) == 1 and len(scene.robots) == 1
        self.bearings = bearings
        self.truth = truth
        self.true_speed = true_speed
        self.on_map_changed = on_map_changed
        self.planner = TeamPlanner(scene)
        self.team_controller = TeamController(scene)
        self.estimator = TrackingEstimator(scene.grid, TrackerConfig(person_radius=scene.subject.radius))
        self._names = tuple(c.name for c in scene.cameras) + tuple(r.name for r in scene.robots)
        self._kinds = (ObserverKind.CAMERA,) * len(scene.cameras) + (ObserverKind.ROBOT,) * len(scene.robots)
        self._sigmas = tuple(c.heading_sigma for c in scene.cameras) + tuple(r.heading_sigma for r in scene.robots)
        self._views = tuple(views) if views else (None,) * len(self._names)
        self.settings = scene.planner
        self.occupied = scene.obstacle_mask()
        self.map_version = 0
        self.tracking = tracking
        self.latch = latch if latch is not None else EStopLatch()
        self.events = events if events is not None else EventLog(None)
        self.teleop: Teleop | None = None
        self.commands: queue.Queue[OperatorCommand] = queue.Queue(maxsize=INBOX_SIZE)
        self._link_ok = [True] * len(self.robots)
        self._fault = [""] * len(self.robots)
        # Latest values, one writer each: sense -> poses/estimate/observers, plan -> team_plan, control ->
        # outputs/snapshot.
        self.poses: list[Pose2D | None] = [r.pose() for r in self.robots]
        self.estimate: TargetEstimate | None = None
        self.observers: tuple[ObserverState, ...] = self._observer_states((None,) * len(self._names), None)
        self.aim: PlanTarget | None = None  # sense -> plan: what to plan for (None before the first sensing)
        self.holding = False  # sense -> control: hold still, nobody sees the target
        self.team_plan: TeamPlan | None = None
        self.outputs: tuple[ControlOutput, ...] = ()
        self.guarded: tuple[str, ...] = ("",) * len(self.robots)
        self.snapshot: Snapshot | None = None
        self.timings_ms: dict[str, float] = {}
        self.health = HealthMonitor(health_limits)

    # ---- the first robot's values, as single-robot code reads them

    @property
    def robot(self) -> Robot:
        return self.robots[0]

    @property
    def pose(self) -> Pose2D | None:
        return self.poses[0]

    @property
    def controller(self) -> Controller:
        return self.team_controller.controllers[0]

    @property
    def latest_plan(self) -> Plan | None:
        return None if self.team_plan is None else self.team_plan.plans[0]

    @property
    def output(self) -> ControlOutput | None:
        return self.outputs[0] if self.outputs else None

    def _who(self, k: int) -> str:
        """How an event names robot ``k``: by name in a team, not at all for a single robot."""
        return "" if len(self.robots) == 1 else f"{self.scene.robots[k].name}: "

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
        """Engage the latch (any thread); the next control cycle commands zero to every robot."""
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
            for robot in self.robots:
                robot.clear_fault()
            self._fault = [""] * len(self.robots)
            self.team_controller.reset(now)
            if held is not None:
                self.events.record(EventKind.RESET, f"E-STOP reset (was: {held.reason})", was=held.reason)
        elif isinstance(cmd, SetTracking):
            if cmd.on and self.latch.engaged:
                self.events.record(EventKind.REFUSED, "start tracking refused: E-STOP is engaged")
                return
            if cmd.on and not self.tracking:
                self.team_controller.reset(now)  # start from rest; stopping keeps the history so bases decelerate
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
        """This cycle's target estimate (also kept as ``estimate``); None until every robot has reported a pose."""
        t0 = time.perf_counter()
        for k, robot in enumerate(self.robots):
            pose = robot.pose()
            if pose is not None:
                self.poses[k] = pose
        estimate = self.estimate
        poses = [p for p in self.poses if p is not None]
        if len(poses) == len(self.robots):
            cameras = len(self.scene.cameras)
            if self.pair:
                observed: tuple[Bearing | None, ...] = self.bearings.step(poses[0], now)
                estimate = self.estimator.step(observed[0], observed[1], now, self.occupied,
                                               sigmas=(self._sigmas[0], self._sigmas[1]))
            else:
                if not isinstance(self.bearings, ObserverSource):
                    raise ViewpointError(f"{self.scene.name}: {type(self.bearings).__name__} gives one stationary "
                                         "and one robot bearing; this scene has more observers")
                observed = self.bearings.observe_all(poses, now)
                seen = [(b, s) for b, s in zip(observed, self._sigmas, strict=True) if b is not None]
                estimate = self.estimator.step_all([b for b, _ in seen], now, self.occupied, [s for _, s in seen])
            self.estimate = estimate
            self.observers = self._observer_states(observed, estimate)
            # The recovery of core.recovery looks along the first stationary ray that sees, from the first robot.
            stationary = next((b for b in observed[:cameras] if b is not None), None)
            mobile = next((b for b in observed[cameras:] if b is not None), None)
            # No bearing (nobody sees the target, or a camera is down), or a fix past the filter's horizon: hold
            # still until it is found again. With only a stationary bearing the plan is for the part of its ray
            # the robot cannot see, which is how it regains sight (see core.recovery).
            self.aim = plan_target(self.scene.grid, self.occupied, estimate, stationary, mobile,
                                   (poses[0].x, poses[0].y), self.estimator.config.horizon, self.aim,
                                   seeks_sight=self.settings.ordering is not Ordering.PRECISION_ONLY,
                                   person_radius=self.scene.subject.radius)
            self.holding = self.aim.aim is Aim.SEARCHING
            self.health.sensed(now, frames_ok(self.bearings), estimate, tracking=self.tracking,
                               planning=self.aim.target is not None)
        self.timings_ms["sense"] = (time.perf_counter() - t0) * 1e3
        return estimate

    def _observer_states(
        self, observed: Sequence[Bearing | None], estimate: TargetEstimate | None
    ) -> tuple[ObserverState, ...]:
        """Every observer's state for this cycle's bearings ``observed`` (one per observer) and ``estimate``."""
        positions: list[tuple[float, float] | None] = [c.position for c in self.scene.cameras]
        positions += [None if p is None else (p.x, p.y) for p in self.poses]
        present = [(k, b) for k, b in enumerate(observed) if b is not None]
        shares: list[float | None] = [None] * len(observed)
        target = None if estimate is None else estimate.position
        if target is not None and len(present) >= 2:
            try:
                part = information_shares([b.origin for _, b in present], target,
                                          [self._sigmas[k] for k, _ in present])
            except ValueError:  # NoFix (collinear bearings), or a non-finite origin: no share is meaningful
                pass
            else:
                shares = [0.0] * len(observed)
                for (k, _), share in zip(present, part, strict=True):
                    shares[k] = float(share)
        return tuple(
            ObserverState(name, kind, position, None if b is None else b.bearing, sigma, share, view)
            for name, kind, position, b, sigma, share, view in zip(
                self._names, self._kinds, positions, observed, self._sigmas, shares, self._views, strict=True)
        )

    def plan(self, now: float) -> Plan | None:
        """One planning round for every robot (``core.team.TeamPlanner``); the first robot's plan."""
        aim = self.aim
        poses = [p for p in self.poses if p is not None]
        if aim is None or aim.target is None or len(poses) != len(self.robots):
            return self.latest_plan
        t0 = time.perf_counter()
        self.team_plan = self.planner.step(aim.target, [(p.x, p.y) for p in poses], self.occupied, self.settings,
                                           now, visible_region=np.array(aim.region).reshape(-1, 2))
        self.timings_ms["plan"] = (time.perf_counter() - t0) * 1e3
        return self.latest_plan

    def _watch_robot(self, k: int, status: RobotStatus) -> None:
        """Link loss ends autonomy and hand drive (of the team); a fault a robot latched (bumper, refused command)
        engages E-STOP."""
        who = self._who(k)
        if status.link_ok != self._link_ok[k]:
            self._link_ok[k] = status.link_ok
            self.events.record(EventKind.LINK, f"{who}link back" if status.link_ok
                               else f"{who}LINK LOST: {status.message}", ok=status.link_ok)
        if not status.link_ok and (self.tracking or self.teleop is not None):
            # When the link comes back the base must not drive off on its own.
            self._set_mode(False, None, "link lost")
        if status.fault and status.fault != self._fault[k]:
            self._fault[k] = status.fault
            self.events.record(EventKind.FAULT, f"{who}robot fault: {status.fault}")
            self.estop(f"{who}robot fault: {status.fault}", "robot")

    def control(self, now: float, dt: float) -> ControlOutput:
        """One control cycle of every robot; returns the first robot's output (all are in ``outputs``)."""
        t0 = time.perf_counter()
        self.drain(now)
        poses = list(self.poses)
        statuses = [robot.status() for robot in self.robots]
        for k, status in enumerate(statuses):
            self._watch_robot(k, status)
        controllers = self.team_controller.controllers
        c = self.settings.c
        guarded = ("",) * len(self.robots)
        known = [p for p in poses if p is not None]
        if self.latch.engaged or len(known) != len(poses):
            # E-STOP bypasses the rate limits: zero now, and forget the motion history.
            if self.tracking or self.teleop is not None:
                self._set_mode(False, None, "E-STOP" if self.latch.engaged else "no pose")
            self.team_controller.reset(now)
            outputs = [ControlOutput(Command.stop(now), _hold(Leaf.HOLD)) for _ in self.robots]
        elif self.teleop is not None or not self.tracking:
            # Stopping from tracking decelerates within the base's limits; hand drive moves the first robot only.
            outputs = [ControlOutput(ctl.step(None, pose, c, now, dt).command, _hold(Leaf.HOLD))
                       for ctl, pose in zip(controllers, known, strict=True)]
            if self.teleop is not None:
                cmd = Command(self.teleop.v, self.teleop.omega, now)
                controllers[0].previous = cmd
                outputs[0] = ControlOutput(cmd, _hold(Leaf.HOLD))
        else:
            team = self.team_controller.step(None if self.holding else self.team_plan, known, c, now, dt)
            outputs, guarded = list(team.outputs), team.guarded
        faults = [command_fault(out.command, ctl.limits.max_speed, ctl.limits.max_turn_rate)
                  for out, ctl in zip(outputs, controllers, strict=True)]
        if any(f is not None for f in faults):
            # The last check before the robots: whatever produced it, a bad command never leaves the pipeline.
            for k, fault in enumerate(faults):
                if fault is not None:
                    self.events.record(EventKind.FAULT, f"{self._who(k)}command refused before sending: {fault}")
                    self.estop(f"{self._who(k)}command refused: {fault}", "pipeline")
            self.team_controller.reset(now)
            outputs = [ControlOutput(Command.stop(now), _hold(Leaf.HOLD)) for _ in self.robots]
        for k, out in enumerate(outputs):
            if out.decision.leaf is Leaf.FAULT:
                self.events.record(EventKind.FAULT, f"{self._who(k)}controller fault: {out.decision.reason}")
        for robot, out in zip(self.robots, outputs, strict=True):
            robot.send(out.command)
        self.outputs, self.guarded = tuple(outputs), guarded
        self.timings_ms["control"] = (time.perf_counter() - t0) * 1e3
        viewpoints = self.team_plan.viewpoints if self.team_plan is not None else (None,) * len(self.robots)
        first = outputs[0]
        self.snapshot = Snapshot(
            stamp=now,
            pose=poses[0],
            estimate=self.estimate,
            plan=self.latest_plan,
            decision=first.decision,
            command=first.command,
            tracking=self.tracking,
            teleop=self.teleop is not None,
            estop=self.latch.state,
            robot_status=statuses[0],
            settings=self.settings,
            occupied=self.occupied,
            map_version=self.map_version,
            timings_ms=dict(self.timings_ms),
            truth_subject=self.truth() if self.truth is not None else None,
            true_speed=self.true_speed() if self.true_speed is not None else None,
            aim=self.aim,
            health=self.health.measure(now, statuses[0], self.latest_plan),
            observers=self.observers,
            robots=tuple(
                RobotState(spec.name, pose, out.command, out.decision, status, viewpoint, why)
                for spec, pose, out, status, viewpoint, why in zip(
                    self.scene.robots, poses, outputs, statuses, viewpoints, guarded, strict=True)
            ),
        )
        return first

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
