"""The control stage: at control rate, evaluate the decision tree on the latest plan and emit a (v, omega) command.

It is also the first guard between a plan and the robot: whatever the plan, the gain or the pose, ``Controller.step``
never returns a command that is non-finite or outside the base's limits. A bad input, a non-finite decision or a bad
command yields a stop and a ``Leaf.FAULT`` decision whose ``reason`` says what was wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.compose import DEFAULT_CONE, Decision, Leaf, decide
from core.control import BaseLimits, to_unicycle
from core.grid import GridSpec
from core.limits import as_float, shown, velocity_problem
from core.messages import Command, Pose2D
from core.planner import Plan
from core.scene import Scene


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """One control cycle's result: the command sent and the tree's decision behind it."""

    command: Command
    decision: Decision


class Controller:
    """Holds the previous command (for rate limits and saddle escape); everything else comes in through ``step``."""

    def __init__(self, scene: Scene, cone: float = DEFAULT_CONE):
        r = scene.robot
        self.grid = scene.grid
        self.limits = BaseLimits(r.max_speed, r.max_turn_rate, r.max_accel, r.max_turn_accel)
        self.cone = cone
        self.previous = Command.stop(0.0)
        self._previous_velocity: tuple[float, float] | None = None
        self._previous_leaf: Leaf | None = None

    def reset(self, now: float) -> None:
        """Forget motion history (after an E-STOP or a stop): the next command starts from rest."""
        self.previous = Command.stop(now)
        self._previous_velocity = None
        self._previous_leaf = None

    def step(self, plan: Plan | None, pose: Pose2D, c: float, now: float, dt: float) -> ControlOutput:
        """Decide and command for the robot at ``pose``. ``c`` is Eq. 3's gain (m/s), ``dt`` the control period (s).

        Returns a stop with a ``Leaf.FAULT`` decision (and forgets the motion history) when ``pose``, ``c`` or ``dt``
        is unusable, when the plan is not on this grid, when the tree gives a non-finite velocity, direction or V,
        or when the command would be non-finite or beyond ``self.limits``.
        """
        problem = _input_problem(pose, c, dt) or _pose_problem(pose, self.grid) or _plan_problem(plan, self.grid.shape)
        if problem is not None:
            return self._fault(problem, now)
        decision = self._decide(plan, pose, c)
        problem = _decision_problem(decision)
        if problem is not None:
            return self._fault(f"decision {decision.leaf.value}: {problem}", now)
        command = to_unicycle(decision.velocity, pose.yaw, self.previous, dt, self.limits, now, decision.descent)
        problem = velocity_problem(command.v, command.omega, self.limits.max_speed, self.limits.max_turn_rate)
        if problem is not None:
            return self._fault(f"command: {problem}", now)
        if decision.leaf.moving:
            self._previous_velocity = decision.velocity
        self._previous_leaf = decision.leaf
        self.previous = command
        return ControlOutput(command, decision)

    def _decide(self, plan: Plan | None, pose: Pose2D, c: float) -> Decision:
        if plan is None:
            return Decision(Leaf.NO_TARGET, (0.0, 0.0), None, float("nan"), "")
        return decide(
            self.grid,
            (pose.x, pose.y),
            plan.dominant,
            plan.subordinate,
            plan.subordinate_within,
            c,
            self.cone,
            self._previous_velocity,
            self._previous_leaf,
            plan.kappa_descent,
        )

    def _fault(self, reason: str, now: float) -> ControlOutput:
        """A stop, with motion history forgotten so that no bad velocity is reused to escape a saddle later."""
        self.reset(now)
        return ControlOutput(self.previous, Decision(Leaf.FAULT, (0.0, 0.0), None, float("nan"), "", reason))


def _input_problem(pose: Pose2D, c: float, dt: float) -> str | None:
    """What is wrong with the cycle's inputs, or None: the pose must be finite, ``c`` and ``dt`` finite and > 0."""
    for name, value in (("pose.x", pose.x), ("pose.y", pose.y), ("pose.yaw", pose.yaw)):
        if not _finite(value):
            return f"{name} must be a finite number, got {shown(value)}"
    if not (_finite(c) and c > 0.0):
        return f"c must be a finite number > 0, got {shown(c)}"
    if not (_finite(dt) and dt > 0.0):
        return f"dt must be a finite number > 0, got {shown(dt)}"
    return None


def _pose_problem(pose: Pose2D, grid: GridSpec) -> str | None:
    """None when the (finite) pose lies within one map size of the map; farther is an odometry fault, not a place.

    Slightly off the map the tree sees walls and holds still; far off it, cell indices overflow.
    """
    xmin, xmax, ymin, ymax = grid.extent
    reach = max(xmax - xmin, ymax - ymin)
    if not (xmin - reach <= pose.x <= xmax + reach and ymin - reach <= pose.y <= ymax + reach):
        return f"pose ({pose.x:g}, {pose.y:g}) m is more than a map size ({reach:g} m) off the map"
    return None


def _plan_problem(plan: Plan | None, shape: tuple[int, int]) -> str | None:
    """What is wrong with the plan's arrays, or None: every field and label map must be on the controller's grid
    (a plan made for another map, say during a scene reload, would be sampled at the wrong cells)."""
    for objective in plan.objectives if plan is not None else ():
        for name, array in (("v", objective.v), ("labels", objective.labels)):
            if array.shape != shape:
                return f"plan {objective.name}.{name} is {array.shape}, the grid is {shape}"
    return None


def _decision_problem(decision: Decision) -> str | None:
    """What is wrong with a decision's velocity (m/s), descent direction or Lyapunov value, or None.

    A field sampled to NaN near the robot gives a "blocked" stop with V = NaN: that is a broken plan, reported as
    such. Only ``no target`` (no field was sampled) has no V.
    """
    if decision.leaf is not Leaf.NO_TARGET and not _finite(decision.lyapunov):
        return f"the Lyapunov value must be finite, got {shown(decision.lyapunov)}"
    if not all(_finite(x) for x in decision.velocity):
        return f"velocity must be finite, got ({', '.join(shown(x) for x in decision.velocity)})"
    if decision.descent is not None and not all(_finite(x) for x in decision.descent):
        return f"descent direction must be finite, got ({', '.join(shown(x) for x in decision.descent)})"
    return None


def _finite(value: object) -> bool:
    """A real number (not bool), finite."""
    number = as_float(value)
    return number is not None and math.isfinite(number)
