"""Several mobile robots: one plan each per cycle in a best-response round, and a guard that keeps them apart.

**The round.** Each plan cycle plans every robot once, in the scene's order. Robot ``k`` plans its own viewpoint
while every other robot holds its current plan: its *viewpoint* (the best goal cell of its last plan, see
:func:`plan_viewpoint`; a robot with no plan yet holds its position). For robot ``k`` the planner is the single
robot's (``core.planner.Planner``, same objectives, same composition), with three changes to its boundary
conditions:

* **precision over everyone:** κ becomes κₙ (``core.fusion.kappa_n_field``) of the stationary cameras, the other
  robots at their held viewpoints and robot ``k`` at each cell, all with σ = 1 rad, so the goal set is where ``k``
  best conditions the team's fix. The singular band is kept only where it still exists: along the line through the
  target on which the fixed observers all lie (one camera and no other robot: the paper's line); once they span the
  plane there is no singular line;
* **the others are obstacles:** a disc around each other robot's *current* position, of radius both robots'
  configuration-space radii plus ``TeamSpec.margin``, is a hard obstacle of every objective of ``k``
  (``Planner.step``'s ``keep_clear``);
* **the others' viewpoints are taken:** the same disc around each other's *held viewpoint* has no fix for ``k``
  (a soft obstacle of precision, released like the singular band if ``k`` stands in it), so two robots never aim
  for one place.

Robot ``k``'s new viewpoint is held by the robots after it in the same round. The precision objective is a common
cost (κₙ of the same target for the same observers), so the round is a sequential best response of a potential
game: with the target and the map still, no robot's new viewpoint raises the team's κₙ over its held one unless
its old one left its goal set (moved out of sight or into another robot's disc).

**The subject-to operator across robots.** Within one robot nothing changes: ``φp ◁ φv`` (or the chosen ordering)
is the single robot's decision tree, run by its own controller on its own plan. Across robots the operator extends
the way the paper implements it, by mapping constraints between controllers' boundary conditions: robot ``k``'s
objectives run subject to the plans the other robots hold, whose footprints (hard obstacles) and viewpoints (soft
obstacles, and fixed observers in κₙ) are mapped into ``k``'s label maps. So for every robot safety is dominant
(walls, the person, the other robots), then its own visibility (each robot keeps the person in sight: correctness
is per robot), then the team's precision; and between robots the order of the round is a priority: a robot earlier
in the round chooses first, and later ones take its choice as a constraint for the rest of the cycle. Nothing a
robot does can undo another's dominant objective: it can only take cells out of the others' goal sets.

**The guard.** Plans are made at plan rate from positions that are then up to one plan period old, so the control
stage adds a last check (:func:`separation_guard`): a forward motion that would bring a robot's stopping point
closer than ``contact + margin / 2`` to another robot's stopping point, while closing in on it, is stopped (the turn
is kept, so it can turn away). ``contact`` is the sum of the footprints' circumscribed radii.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from core.compose import Leaf
from core.controller import Controller, ControlOutput
from core.fusion import kappa_n, kappa_n_field, singular_direction
from core.geometry import MIN_RANGE, NoFix
from core.grid import GOAL, GridSpec
from core.messages import Command, Pose2D
from core.objectives import disc_mask, line_band_mask
from core.planner import Plan, Planner, PlannerInputError, TaskMasks, finite_xy, task_masks
from core.scene import Ordering, PlannerSpec, RobotSpec, Scene, TeamSpec


@dataclass(frozen=True, slots=True)
class TeamPlan:
    """One round: each robot's plan and viewpoint (world m), in the scene's order, and the team's κₙ.

    ``kappa_n`` (m²/rad², σ = 1) is that of every stationary camera and every robot at its viewpoint for ``target``
    (world m); None when they give no fix.
    """

    stamp: float
    target: tuple[float, float]
    names: tuple[str, ...]
    plans: tuple[Plan, ...]
    viewpoints: tuple[tuple[float, float], ...]
    kappa_n: float | None


def plan_viewpoint(plan: Plan, grid: GridSpec, position: tuple[float, float]) -> tuple[float, float]:
    """Where ``plan`` takes its robot, now at ``position`` (world m): the goals are those of the objective it
    converges last (the subordinate within the dominant, or the single one). A robot already in one of them stays
    where it is (the tree holds it there: leaf ``11`` or ``1``), so that is its viewpoint; otherwise it is the
    centre of the goal cell of lowest κ, world m.

    For visibility alone (no precision goal), or a plan without a goal that has a fix, it is ``position``.
    """
    if plan.ordering is Ordering.VISIBILITY_ONLY:
        return position
    final = plan.subordinate_within if plan.subordinate_within is not None else plan.dominant
    goals = (final.labels == GOAL) & plan.kappa_valid
    ix, iy = grid.world_to_cell(position)
    if not goals.any() or (grid.contains_cell(ix, iy) and goals[iy, ix]):
        return position
    flat = int(np.argmin(np.where(goals, plan.kappa, np.inf)))
    iy, ix = divmod(flat, grid.nx)
    x, y = grid.cell_center(ix, iy)
    return float(x), float(y)


class _MemberPlanner(Planner):
    """One robot's planner in a team: precision is κₙ over the observers set in ``others`` for the next step, with
    the cells in ``taken`` (the other robots' viewpoints) given no fix."""

    def __init__(self, scene: Scene, solver_options: dict[str, Any] | None):
        super().__init__(scene, solver_options)
        self.others = np.zeros((0, 2))
        self.taken: np.ndarray | None = None

    def task_masks(self, settings: PlannerSpec, target: tuple[float, float], robot_cell: tuple[int, int]) -> TaskMasks:
        base = task_masks(self.scene, settings, target, robot_cell)
        others = self.others[np.hypot(*(self.others - np.asarray(target)).T) >= MIN_RANGE]
        kappa, valid = kappa_n_field(self.grid, others, target)
        direction = singular_direction(others, target)
        if direction is None:
            band = np.zeros(self.grid.shape, dtype=bool)
        else:
            ahead = (target[0] + direction[0], target[1] + direction[1])
            band = line_band_mask(self.grid, target, ahead, settings.singular_band)
        if self.taken is not None:
            valid = valid & ~self.taken
        return replace(base, kappa=kappa, kappa_valid=valid, band=band)


class TeamPlanner:
    """Plans every robot of ``scene`` once per :meth:`step` (see the module docstring); holds each robot's planner
    and the viewpoints of the last round."""

    def __init__(self, scene: Scene, solver_options: dict[str, Any] | None = None):
        self.scene = scene
        # One robot with one stationary camera is the paper's case: the single robot's planner, exactly (with its
        # final κ descent, which a member's κₙ field would not follow).
        alone = len(scene.robots) == 1 and len(scene.cameras) == 1
        kind = Planner if alone else _MemberPlanner
        self.members: tuple[Planner, ...] = tuple(kind(replace(scene, robot=r), solver_options) for r in scene.robots)
        self.viewpoints: tuple[tuple[float, float], ...] | None = None

    def step(
        self,
        target: tuple[float, float],
        positions: Sequence[tuple[float, float]],
        occupied: np.ndarray,
        settings: PlannerSpec,
        now: float,
        visible_region: np.ndarray | None = None,
    ) -> TeamPlan:
        """One best-response round for ``target`` (world m) with the robots at ``positions`` (world m, one per
        robot in the scene's order) on map ``occupied`` (bool (ny, nx)); ``visible_region`` (world m, (n, 2)) is
        what every robot must see besides the target (``Planner.step``). Raises PlannerInputError for a wrong
        number of positions or a non-finite one (and as ``Planner.step`` for the rest)."""
        robots = self.scene.robots
        if len(positions) != len(robots):
            raise PlannerInputError(f"TeamPlanner.step: {len(robots)} robots need {len(robots)} positions, "
                                    f"got {len(positions)}")
        here = [finite_xy(f"positions[{k}]", p, "TeamPlanner.step") for k, p in enumerate(positions)]
        goal = finite_xy("target", target, "TeamPlanner.step")
        held = list(self.viewpoints) if self.viewpoints is not None else list(here)
        cameras = [c.position for c in self.scene.cameras]
        grid = self.scene.grid
        plans = []
        for k, member in enumerate(self.members):
            others = [j for j in range(len(robots)) if j != k]
            keep_clear = taken = None
            for j in others:
                gap = self.scene.team.keep_apart(robots[k], robots[j])
                near, aimed = disc_mask(grid, here[j], gap), disc_mask(grid, held[j], gap)
                keep_clear = near if keep_clear is None else keep_clear | near
                taken = aimed if taken is None else taken | aimed
            if isinstance(member, _MemberPlanner):
                member.others = np.array(cameras + [held[j] for j in others], dtype=np.float64).reshape(-1, 2)
                member.taken = taken
            plan = member.step(goal, here[k], occupied, settings, now, keep_clear=keep_clear,
                               visible_region=visible_region)
            held[k] = plan_viewpoint(plan, grid, here[k])
            plans.append(plan)
        self.viewpoints = tuple(held)
        return TeamPlan(now, goal, tuple(r.name for r in robots), tuple(plans), self.viewpoints,
                        team_kappa_n(self.scene, self.viewpoints, goal))


def team_kappa_n(
    scene: Scene, robot_positions: Sequence[tuple[float, float]], target: tuple[float, float]
) -> float | None:
    """κₙ (m²/rad², σ = 1) of every stationary camera of ``scene`` and the robots at ``robot_positions`` (world m)
    seeing ``target`` (world m), or None when they give no fix."""
    observers = [c.position for c in scene.cameras] + [(float(p[0]), float(p[1])) for p in robot_positions]
    try:
        return kappa_n(observers, target)
    except NoFix:
        return None


# --------------------------------------------------------------------------------------------------------------------
# Control: each robot's controller, then the guard


def stopping_point(pose: Pose2D, v: float, dt: float, max_accel: float) -> tuple[float, float]:
    """Where a base at ``pose`` moving at ``v`` (m/s, along its heading) stops if it keeps ``v`` for ``dt`` (s) and
    then brakes at ``max_accel`` (m/s²): world m."""
    reach = v * dt + math.copysign(v * v / (2.0 * max_accel), v)
    return pose.x + reach * math.cos(pose.yaw), pose.y + reach * math.sin(pose.yaw)


def contact_distance(a: RobotSpec, b: RobotSpec) -> float:
    """The centre distance (m) at which the circumscribed discs of two footprints touch."""
    return 0.5 * (math.hypot(*a.footprint) + math.hypot(*b.footprint))


@dataclass(frozen=True, slots=True)
class Neighbour:
    """Another robot as the guard sees it: its pose, its commanded forward speed (m/s) and its spec."""

    pose: Pose2D
    v: float
    spec: RobotSpec


def separation_guard(
    pose: Pose2D,
    command: Command,
    spec: RobotSpec,
    neighbours: Sequence[Neighbour],
    team: TeamSpec,
    dt: float,
) -> tuple[Command, str]:
    """``command`` for the robot at ``pose``, or the same with ``v = 0`` when its stopping point (after ``dt`` s of
    ``command``, then braking) comes closer than ``contact + team.margin / 2`` to a neighbour's stopping point while
    moving towards it. Returns the command and why it was stopped ("" when it was not)."""
    mine = stopping_point(pose, command.v, dt, spec.max_accel)
    for other in neighbours:
        theirs = stopping_point(other.pose, other.v, dt, other.spec.max_accel)
        least = contact_distance(spec, other.spec) + 0.5 * team.margin
        after = math.dist(mine, theirs)
        if after < least and after < math.dist((pose.x, pose.y), theirs):
            reason = f"{other.spec.name} would be {after:.2f} m away (keep {least:.2f} m)"
            return Command(0.0, command.omega, command.stamp), reason
    return command, ""


@dataclass(frozen=True, slots=True)
class TeamControl:
    """One control cycle of the team: each robot's output (its command after the guard) and, per robot, why the
    guard stopped it ("" when it did not)."""

    outputs: tuple[ControlOutput, ...]
    guarded: tuple[str, ...]


class TeamController:
    """One :class:`core.controller.Controller` per robot, then :func:`separation_guard` against the others."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.controllers = tuple(Controller(replace(scene, robot=r)) for r in scene.robots)

    def step(self, plan: TeamPlan | None, poses: Sequence[Pose2D], c: float, now: float, dt: float) -> TeamControl:
        """Commands for the robots at ``poses`` (scene order) from ``plan`` (None: no target, every robot holds)."""
        robots = self.scene.robots
        outputs = [
            ctl.step(None if plan is None else plan.plans[k], poses[k], c, now, dt)
            for k, ctl in enumerate(self.controllers)
        ]
        guarded: list[str] = []
        for k, out in enumerate(outputs):
            neighbours = [Neighbour(poses[j], outputs[j].command.v, robots[j]) for j in range(len(robots)) if j != k]
            command, why = separation_guard(poses[k], out.command, robots[k], neighbours, self.scene.team, dt)
            if why and out.decision.leaf is not Leaf.FAULT:
                # The base is told to stop its forward motion: the controller's rate limits start from that.
                self.controllers[k].previous = command
                outputs[k] = ControlOutput(command, out.decision)
            guarded.append(why)
        return TeamControl(tuple(outputs), tuple(guarded))

    def reset(self, now: float) -> None:
        for ctl in self.controllers:
            ctl.reset(now)
