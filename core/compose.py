"""The subject-to composition (Section 7) and its decision tree (Figure 2), evaluated every control cycle.

Figure 2 is not in the text; this is the tree reconstructed from Sections 4 and 7. For ``phi_s <| phi_d`` ("run the
subordinate s subject to the dominant d") each controller's state is one of

* ``1``  - converged: the robot's cell is one of its goals;
* ``0*`` - running, not converged;
* ``-``  - cannot run.

The leaf is the pair (dominant, subordinate):

===========  =====================================================================================================
leaf         rule
===========  =====================================================================================================
``11``       d converged and s converged (within d's goal set): task accomplished, the robot holds still.
``1κ``       (beyond the paper) every objective converged, and kappa still falls inside their goal sets: a
             continuous kappa descent that stays inside them (see below); ``11`` (or ``1``) once it settles.
``10*``      d converged; s runs steepest descent on phi_s|d, the subordinate with d's non-goal cells mapped as
             obstacles (the paper's implementation of <|), so every step stays inside d's goal set.
``10*-``     as ``10*`` but phi_s|d is at a saddle: the previous command is reused (K*-) to escape it.
``1-``       d converged but s cannot run (no goal of s inside d's goal set is reachable): hold still.
``0*0*``     d not converged; a direction of d's equivalence class also descends phi_s: run it (s runs in d's
             null space). The speed is d's, c sqrt(phi_d).
``0*1``      d not converged, s converged (the robot's cell is one of s's own goals): the direction of d's equivalence
             class nearest d's steepest descent that keeps s converged (the next cell ahead is still one of s's
             goals, so phi_s does not rise). The speed is d's. With no such direction, ``0*-``.
``0*-``      d not converged and no direction of its class descends phi_s (or keeps a converged s converged):
             d runs steepest descent (K_d*).
``0*-*``     d at a saddle: the previous command is reused (K_d*-), whatever s says.
``--``       d cannot run (no goal reachable from the robot): hold still.
===========  =====================================================================================================

The leaf ``0*1`` completes the reconstruction: the dominant-running branch must cover every state of s, and the
text gives rules for s running (``0*0*``) and s unable to run (``0*-``) but none for s converged. There the rule of
the subject-to operator, "run s in d's null space", reduces to "do not undo s": any direction of d's class that does
not raise phi_s is s's null-space choice, and among those the one nearest d's steepest descent keeps d's descent
rate highest. Without it a converged subordinate was left by the first step of d (``0*-``), and nothing kept it.

**Hysteresis between ``0*0*`` and ``0*-``.** The null-space choice is discontinuous where the subordinate's
descent stops reaching into d's class: a cone edge that descends phi_s by a hair one cycle, none the next. Where
e_s is nearly opposite e_d (a watershed of phi_d, or the subordinate pulling round the other side of an obstacle),
e_d itself swings as the robot moves a few centimetres, and a tree that switched leaves on the sign alone flipped
the commanded direction by up to 110 degrees from one cycle to the next: the base, which drives only along a
descending heading, turned on the spot (``paper_late_60``: 50 s beside the crate). So ``0*0*`` is entered (from
any other leaf) only when its direction descends phi_s at no less than ``NULL_SPACE_ENTRY`` (cos 30 degrees) of its
steepest rate, i.e. lies within 30 degrees of e_s (with the 70 degree cone: e_d and e_s at most 100 degrees apart),
and left only when it no longer descends phi_s at all (160 degrees apart). In the band between the two the previous
leaf holds. Both branches keep d's descent guarantee (the cone), so the hysteresis changes which direction of d's
class is taken, never whether d descends. Measured with vision: an entry at 20 degrees still let the robot of
``paper_late_60`` re-enter ``0*0*`` every 2 s (blind 16 s); at 45 degrees it left the crate at once, but in
``two_rooms_occluder`` turned 3 s on the spot at the cone's edge before going round the panel (blind 10.8 s); at 30
degrees both keep sight within the criteria (0 s and 6.7 s).

**The final kappa descent** (``1κ``, issue 10 item 7). A goal set is a region, and the tree stops at its edge:
the paper room's robot held at kappa 6.53 where the best cell on its side had 4.68, and visibility alone stopped
wherever sight began (final kappa percentile 0.69). So where every objective of the ordering has converged (``1``
or ``11``), the robot goes on down the gradient of ln kappa (central differences of ``core.geometry.kappa``, the
exact condition number, not the cell map), taking the direction within the cone of the steepest descent nearest
it whose point half a cell ahead is still inside every converged objective's goal set and inside what precision
admits (outside configuration space, the person's and the clearance discs and the singular band:
``KappaDescent.admissible``). The speed is c sqrt(g), g the relative fall of kappa over one cell (at most 1), and
no more than sqrt(2 a d), d the distance to the set's edge ahead (less half a cell) and a the base's braking, so
it stops inside the set; V is kappa itself, which the direction descends (and the V of ``1`` and ``11`` too
while the descent is on, since the base still brakes after it settles). It settles (back to ``11`` / ``1``) where
kappa falls by less than ``KAPPA_SETTLED`` over a cell or no such direction is left. It needs the plan's
``KappaDescent``; without one (a hand-made plan) the converged leaves hold still as in the paper.

A single objective (visibility only, precision only) uses the leaves ``1``, ``1κ``, ``0*``, ``0*-*`` (saddle) and
``-``. Outside the tree, ``no target`` means there is no estimate to plan for and ``hold`` that the operator holds the
robot (not tracking, E-STOP or teleoperation); the robot does not move autonomously in either. ``fault`` means the
controller refused a command it computed (non-finite, or outside the base's limits) and stopped the base instead.
The Lyapunov function V of a cycle is phi of the controller whose field sets the speed: d, except in the ``10*``
branch where it is phi_s|d.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core.control import FieldSample, null_space_direction, sample_field, speed
from core.geometry import NoFix, kappa
from core.grid import GOAL, GridSpec


class Leaf(enum.Enum):
    """The decision-tree leaves (see the module docstring). Values are the paper's notation."""

    BOTH_CONVERGED = "11"
    KAPPA_DESCENT = "1κ"
    SUBORDINATE_RUNNING = "10*"
    SUBORDINATE_SADDLE = "10*-"
    SUBORDINATE_BLOCKED = "1-"
    BOTH_RUNNING = "0*0*"
    DOMINANT_KEEPS_SUBORDINATE = "0*1"
    DOMINANT_ONLY = "0*-"
    DOMINANT_SADDLE = "0*-*"
    DOMINANT_BLOCKED = "--"
    CONVERGED = "1"
    RUNNING = "0*"
    BLOCKED = "-"
    NO_TARGET = "no target"
    HOLD = "hold"
    FAULT = "fault"

    @property
    def moving(self) -> bool:
        return self in _MOVING


_MOVING = {
    Leaf.KAPPA_DESCENT,
    Leaf.SUBORDINATE_RUNNING,
    Leaf.SUBORDINATE_SADDLE,
    Leaf.BOTH_RUNNING,
    Leaf.DOMINANT_KEEPS_SUBORDINATE,
    Leaf.DOMINANT_ONLY,
    Leaf.DOMINANT_SADDLE,
    Leaf.RUNNING,
}


@dataclass(frozen=True, slots=True)
class SolvedObjective:
    """An objective's labels (int8 (ny, nx)) and its harmonic solution's ``v = 1 - phi`` (float64 (ny, nx))."""

    name: str
    labels: np.ndarray
    v: np.ndarray

    def sample(self, grid: GridSpec, point: tuple[float, float]) -> FieldSample:
        return sample_field(self.v, self.labels, grid, point)


@dataclass(frozen=True, slots=True)
class Decision:
    """One evaluation of the tree: the leaf, the world velocity to follow (m/s), the descent direction that the
    base must respect (unit vector or None), the Lyapunov value V and which field defines it. ``reason`` says what
    was wrong for a ``Leaf.FAULT`` decision, and is empty otherwise."""

    leaf: Leaf
    velocity: tuple[float, float]
    descent: tuple[float, float] | None
    lyapunov: float
    running: str
    reason: str = ""


@dataclass(frozen=True, slots=True, eq=False)
class KappaDescent:
    """What the final kappa descent needs (see the module docstring): the stationary camera's and the target's world
    positions (m), ``admissible`` (bool (ny, nx)): the cells precision admits, outside configuration space, the
    person's keep-out disc, the clearance disc and the singular band, with a fix; and ``max_accel`` (m/s^2), the
    base's braking, so the descent slows in time to stop inside the goal set."""

    camera: tuple[float, float]
    target: tuple[float, float]
    admissible: np.ndarray
    max_accel: float


#: The final kappa descent settles where kappa falls by less than this fraction over one cell.
KAPPA_SETTLED = 0.01
#: The final kappa descent looks this far (m) ahead for the edge of the goal set it must stop before.
LOOKAHEAD = 1.0


def _room_ahead(
    grid: GridSpec, point: tuple[float, float], inside: Callable[[int, int], bool], e: tuple[float, float],
    limit: float,
) -> float:
    """How far (m, at most ``limit``) along unit ``e`` from world ``point`` (m) every point lies in a cell for which
    ``inside`` holds, sampled every quarter cell or 2 cm, whichever is finer."""
    step = min(0.25 * grid.resolution, 0.02)
    for n in range(1, int(limit / step) + 1):
        ix, iy = grid.world_to_cell((point[0] + n * step * e[0], point[1] + n * step * e[1]))
        if not (grid.contains_cell(ix, iy) and inside(ix, iy)):
            return (n - 1) * step
    return limit


def _log_kappa_gradient(descent: KappaDescent, point: tuple[float, float], h: float) -> tuple[float, float] | None:
    """The gradient of ln kappa (1/m) at world ``point`` by central differences of step ``h`` (m); None where a
    sample has no fix."""
    samples = []
    for dx, dy in ((h, 0.0), (-h, 0.0), (0.0, h), (0.0, -h)):
        try:
            samples.append(math.log(kappa(descent.camera, (point[0] + dx, point[1] + dy), descent.target)))
        except NoFix:
            return None
    gx, gy = (samples[0] - samples[1]) / (2.0 * h), (samples[2] - samples[3]) / (2.0 * h)
    return (gx, gy) if math.isfinite(gx) and math.isfinite(gy) else None


def _refine(
    grid: GridSpec,
    point: tuple[float, float],
    descent: KappaDescent | None,
    goal_sets: tuple[np.ndarray, ...],
    c: float,
    cone: float,
    settled: Decision,
) -> Decision:
    """The ``1κ`` decision at world ``point`` (m) inside the goal cells of every label map of ``goal_sets`` (int8
    (ny, nx)) and ``descent.admissible``, or ``settled`` (the converged leaf) when kappa has settled there."""
    if descent is None:
        return settled
    try:
        value = kappa(descent.camera, point, descent.target)
    except NoFix:
        return settled
    # Once the final descent is on, kappa is the Lyapunov function of the converged leaves too: the base still
    # brakes after it settles, and phi's interpolant is not flat inside a goal set.
    settled = Decision(settled.leaf, (0.0, 0.0), None, value, "kappa")
    gradient = _log_kappa_gradient(descent, point, 0.05 * grid.resolution)
    if gradient is None:
        return settled
    fall = math.hypot(*gradient) * grid.resolution  # the relative fall of kappa over one cell
    if fall < KAPPA_SETTLED:
        return settled
    steepest = (-gradient[0] / (fall / grid.resolution), -gradient[1] / (fall / grid.resolution))
    admissible = descent.admissible

    def inside(ix: int, iy: int) -> bool:
        return bool(admissible[iy, ix]) and all(labels[iy, ix] == GOAL for labels in goal_sets)

    half = 0.5 * grid.resolution
    e = _within_cone(grid, point, inside, steepest, cone, half)
    if e is None:
        return settled
    # No faster than the base can brake to a stop before the edge ahead (sqrt(2 a d)), so it stops inside the goal
    # set instead of overshooting it.
    room = _room_ahead(grid, point, inside, e, half + LOOKAHEAD) - half
    if room < 0.01 * grid.resolution:  # at the edge (to rounding): settled
        return settled
    k = min(speed(c, min(fall, 1.0)), math.sqrt(2.0 * descent.max_accel * room))
    return Decision(Leaf.KAPPA_DESCENT, (k * e[0], k * e[1]), steepest, value, "kappa")


def _reuse(previous: tuple[float, float] | None) -> tuple[float, float]:
    return previous if previous is not None else (0.0, 0.0)


def decide(
    grid: GridSpec,
    point: tuple[float, float],
    dominant: SolvedObjective,
    subordinate: SolvedObjective | None,
    subordinate_within: SolvedObjective | None,
    c: float,
    cone: float,
    previous_velocity: tuple[float, float] | None,
    previous_leaf: Leaf | None = None,
    kappa_descent: KappaDescent | None = None,
) -> Decision:
    """Evaluate the decision tree at world ``point`` (m).

    ``dominant`` is phi_d; ``subordinate`` phi_s on its own constraints (used for the null-space choice while d runs);
    ``subordinate_within`` phi_s|d. Both are None for a single objective. ``c`` is the gain of Eq. 3 (m/s),
    ``cone`` the half-angle (rad) of the equivalence class used, ``previous_velocity`` the last world velocity
    commanded (for saddle escape), ``previous_leaf`` the last cycle's leaf (for the hysteresis between ``0*0*`` and
    ``0*-``, see the module docstring; None counts as any leaf other than ``0*0*``). ``kappa_descent`` enables the
    final kappa descent (``1κ``) at the converged leaves.
    """
    d = dominant.sample(grid, point)
    single = subordinate is None
    if not d.reachable:
        return Decision(Leaf.BLOCKED if single else Leaf.DOMINANT_BLOCKED, (0.0, 0.0), None, d.phi, dominant.name)
    if d.at_goal:
        if single:
            converged = Decision(Leaf.CONVERGED, (0.0, 0.0), None, d.phi, dominant.name)
            return _refine(grid, point, kappa_descent, (dominant.labels,), c, cone, converged)
        assert subordinate_within is not None
        s = subordinate_within.sample(grid, point)
        if not s.reachable:
            return Decision(Leaf.SUBORDINATE_BLOCKED, (0.0, 0.0), None, s.phi, subordinate_within.name)
        if s.at_goal:
            both = Decision(Leaf.BOTH_CONVERGED, (0.0, 0.0), None, s.phi, subordinate_within.name)
            goal_sets = (dominant.labels, subordinate_within.labels)
            return _refine(grid, point, kappa_descent, goal_sets, c, cone, both)
        if s.saddle:
            return Decision(
                Leaf.SUBORDINATE_SADDLE, _reuse(previous_velocity), None, s.phi, subordinate_within.name
            )
        e = s.descent
        assert e is not None
        k = speed(c, s.phi)
        return Decision(Leaf.SUBORDINATE_RUNNING, (k * e[0], k * e[1]), e, s.phi, subordinate_within.name)
    if d.saddle:
        return Decision(Leaf.DOMINANT_SADDLE, _reuse(previous_velocity), None, d.phi, dominant.name)
    e_d = d.descent
    assert e_d is not None
    k = speed(c, d.phi)
    if subordinate is None:
        return Decision(Leaf.RUNNING, (k * e_d[0], k * e_d[1]), e_d, d.phi, dominant.name)
    s = subordinate.sample(grid, point)
    if s.at_goal:
        goals = subordinate.labels

        def in_goals(ix: int, iy: int) -> bool:
            return bool(goals[iy, ix] == GOAL)

        kept = _within_cone(grid, point, in_goals, e_d, cone, grid.resolution)
        if kept is not None:
            return Decision(Leaf.DOMINANT_KEEPS_SUBORDINATE, (k * kept[0], k * kept[1]), e_d, d.phi, dominant.name)
        return Decision(Leaf.DOMINANT_ONLY, (k * e_d[0], k * e_d[1]), e_d, d.phi, dominant.name)
    e_s = s.descent
    e = null_space_direction(e_d, e_s, cone) if e_s is not None else None
    entering = previous_leaf is not Leaf.BOTH_RUNNING
    if e is not None and e_s is not None and entering and e[0] * e_s[0] + e[1] * e_s[1] < NULL_SPACE_ENTRY:
        e = None  # too weak a descent of phi_s to switch to: stay with d's steepest descent
    if e is None:
        return Decision(Leaf.DOMINANT_ONLY, (k * e_d[0], k * e_d[1]), e_d, d.phi, dominant.name)
    return Decision(Leaf.BOTH_RUNNING, (k * e[0], k * e[1]), e_d, d.phi, dominant.name)


#: Entering ``0*0*`` needs its direction to descend phi_s at least this fraction of phi_s's steepest rate (within 30
#: degrees of it); staying in it needs more than 0 (see the module docstring).
NULL_SPACE_ENTRY = math.cos(math.radians(30.0))

#: The directions tried by ``_within_cone``: this far apart (rad), from the steepest descent outwards.
_KEEP_STEP = math.radians(5.0)


def _within_cone(
    grid: GridSpec,
    point: tuple[float, float],
    inside: Callable[[int, int], bool],
    e_d: tuple[float, float],
    cone: float,
    reach: float,
) -> tuple[float, float] | None:
    """The unit vector within ``cone`` (rad) of ``e_d`` nearest it whose point ``reach`` (m) ahead of world ``point``
    (m) lies in a cell ``(ix, iy)`` of the grid for which ``inside`` holds, or None when every such step leaves."""
    steps = int(cone // _KEEP_STEP)
    for k in range(steps + 1):
        for sign in ((1,) if k == 0 else (1, -1)):
            turn = sign * k * _KEEP_STEP
            c, s = math.cos(turn), math.sin(turn)
            e = (c * e_d[0] - s * e_d[1], s * e_d[0] + c * e_d[1])
            ix, iy = grid.world_to_cell((point[0] + reach * e[0], point[1] + reach * e[1]))
            if grid.contains_cell(ix, iy) and inside(ix, iy):
                return e
    return None


DEFAULT_CONE = math.radians(70.0)
