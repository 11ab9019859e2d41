"""The control stage: at control rate, evaluate the decision tree on the latest plan and emit a (v, omega) command."""

from __future__ import annotations

from dataclasses import dataclass

from core.compose import DEFAULT_CONE, Decision, Leaf, decide
from core.control import BaseLimits, to_unicycle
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

    def reset(self, now: float) -> None:
        """Forget motion history (after an E-STOP or a stop): the next command starts from rest."""
        self.previous = Command.stop(now)
        self._previous_velocity = None

    def step(self, plan: Plan | None, pose: Pose2D, c: float, now: float, dt: float) -> ControlOutput:
        """Decide and command for the robot at ``pose``. ``c`` is Eq. 3's gain (m/s), ``dt`` the control period (s)."""
        if plan is None:
            decision = Decision(Leaf.NO_TARGET, (0.0, 0.0), None, float("nan"), "")
        else:
            decision = decide(
                self.grid,
                (pose.x, pose.y),
                plan.dominant,
                plan.subordinate,
                plan.subordinate_within,
                c,
                self.cone,
                self._previous_velocity,
            )
        command = to_unicycle(decision.velocity, pose.yaw, self.previous, dt, self.limits, now, decision.descent)
        if decision.leaf.moving:
            self._previous_velocity = decision.velocity
        self.previous = command
        return ControlOutput(command, decision)
