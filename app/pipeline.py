"""One pipeline for every clock: sensing, planning and control stages wired to a robot and an observation source.

``Pipeline`` owns the stages and the latest value of every stream (one writer each). Its ``sense``, ``plan`` and
``control`` methods are what a clock calls: the headless runner calls them in one loop on simulated time, the console
runtime calls each from its own thread on the wall clock. Nothing here sleeps or reads a clock except to time itself.
"""

from __future__ import annotations

import math
import queue
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Protocol

import numpy as np

from core.compose import Decision, Leaf
from core.controller import ControlOutput, Controller
from core.estimator import TriangulationEstimator
from core.messages import Bearing, Command, Pose2D, TargetEstimate
from core.planner import Plan, Planner
from core.scene import PlannerSpec, Scene
from drivers.robot import Robot, RobotStatus


class BearingSource(Protocol):
    """Where bearings come from: simulated ideal observations, or cameras plus correspondence."""

    def step(self, robot_pose: Pose2D, now: float) -> tuple[Bearing | None, Bearing | None]: ...


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Everything a viewer needs about one moment, swapped atomically by the control stage.

    ``truth_subject`` is the simulated ground truth (None on hardware). Times in seconds, durations in ms.
    """

    stamp: float
    pose: Pose2D | None
    estimate: TargetEstimate | None
    plan: Plan | None
    decision: Decision | None
    command: Command
    tracking: bool
    estopped: bool
    robot_status: RobotStatus
    settings: PlannerSpec
    timings_ms: dict[str, float] = field(default_factory=dict)
    truth_subject: tuple[float, float] | None = None


# Operator commands: small frozen messages that viser callbacks put on the queue; only the runtime applies them.


@dataclass(frozen=True, slots=True)
class SetTracking:
    on: bool


@dataclass(frozen=True, slots=True)
class EStop:
    pass


@dataclass(frozen=True, slots=True)
class ResetEStop:
    pass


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
    ):
        self.scene = scene
        self.robot = robot
        self.bearings = bearings
        self.truth = truth
        self.on_map_changed = on_map_changed
        self.planner = Planner(scene)
        self.controller = Controller(scene)
        self.estimator = TriangulationEstimator()
        self.settings = scene.planner
        self.occupied = scene.obstacle_mask()
        self.tracking = tracking
        self.estopped = False
        self.teleop: Teleop | None = None
        self.commands: queue.SimpleQueue[OperatorCommand] = queue.SimpleQueue()
        # Latest values, one writer each: sense -> pose/estimate, plan -> plan, control -> output/snapshot.
        self.pose: Pose2D | None = robot.pose()
        self.estimate: TargetEstimate | None = None
        self.holding = False  # sense -> control: hold still, the target is not seen
        self.latest_plan: Plan | None = None
        self.output: ControlOutput | None = None
        self.snapshot: Snapshot | None = None
        self.timings_ms: dict[str, float] = {}

    # ---- operator commands (drained by the control stage, so there is one writer of the state they change)

    def submit(self, command: OperatorCommand) -> None:
        """Queue an operator command; safe from any thread (viser callbacks call this and nothing else)."""
        self.commands.put(command)

    def _apply(self, cmd: OperatorCommand, now: float) -> None:
        if isinstance(cmd, EStop):
            self.estopped = True
            self.tracking = False
            self.teleop = None
        elif isinstance(cmd, ResetEStop):
            self.estopped = False
            self.controller.reset(now)
        elif isinstance(cmd, SetTracking):
            if cmd.on and not self.tracking:
                self.controller.reset(now)  # start from rest; stopping keeps the history so the base decelerates
            self.tracking = cmd.on and not self.estopped
            self.teleop = None
        elif isinstance(cmd, ChangeSettings):
            self.settings = replace(self.settings, **dict(cmd.changes))
        elif isinstance(cmd, EditCells):
            occupied = self.occupied.copy()
            for ix, iy in cmd.cells:
                if 0 <= iy < occupied.shape[0] and 0 <= ix < occupied.shape[1]:
                    occupied[iy, ix] = cmd.occupied
            self.occupied = occupied
            if self.on_map_changed is not None:
                self.on_map_changed(occupied)
        elif isinstance(cmd, Teleop):
            moving = (cmd.v, cmd.omega) != (0.0, 0.0)
            self.teleop = cmd if moving and not self.estopped else None
            if moving:
                self.tracking = False

    def drain(self, now: float) -> None:
        while True:
            try:
                cmd = self.commands.get_nowait()
            except queue.Empty:
                return
            self._apply(cmd, now)

    # ---- stages

    def sense(self, now: float) -> TargetEstimate:
        t0 = time.perf_counter()
        pose = self.robot.pose()
        if pose is not None:
            self.pose = pose
        estimate = self.estimate
        if self.pose is not None:
            stationary, mobile = self.bearings.step(self.pose, now)
            estimate = self.estimator.step(stationary, mobile, now)
            self.estimate = estimate
            # No fix and no stationary bearing: nobody sees the target (or a camera is down), so hold still until it
            # is found again. With only the mobile bearing missing (the target hidden from the robot) the robot goes
            # on towards the vantage point planned from the last fix, which is how it regains sight.
            self.holding = not estimate.ok and stationary is None
        self.timings_ms["sense"] = (time.perf_counter() - t0) * 1e3
        return estimate

    def plan(self, now: float) -> Plan | None:
        estimate, pose = self.estimate, self.pose
        if estimate is None or estimate.position is None or pose is None:
            return self.latest_plan
        t0 = time.perf_counter()
        plan = self.planner.step(estimate.position, (pose.x, pose.y), self.occupied, self.settings, now)
        self.timings_ms["plan"] = (time.perf_counter() - t0) * 1e3
        self.latest_plan = plan
        return plan

    def control(self, now: float, dt: float) -> ControlOutput:
        t0 = time.perf_counter()
        self.drain(now)
        pose = self.pose
        status = self.robot.status()
        if not status.link_ok and (self.tracking or self.teleop is not None):
            # A lost link ends autonomy and hand drive: when it comes back the base must not drive off on its own.
            self.tracking = False
            self.teleop = None
        if self.estopped or pose is None:
            # E-STOP bypasses the rate limits: zero now, and forget the motion history.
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
            plan = self.latest_plan if (self.estimate is not None and self.estimate.position is not None) else None
            if self.holding:
                plan = None
            output = self.controller.step(plan, pose, self.settings.c, now, dt)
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
            estopped=self.estopped,
            robot_status=status,
            settings=self.settings,
            timings_ms=dict(self.timings_ms),
            truth_subject=self.truth() if self.truth is not None else None,
        )
        return output


def _hold(leaf: Leaf) -> Decision:
    return Decision(leaf, (0.0, 0.0), None, math.nan, "")
