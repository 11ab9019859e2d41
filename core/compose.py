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
any other leaf) only when its direction descends phi_s at no less than ``NULL_SPACE_ENTRY`` (cos 45 degrees) of its
steepest rate, i.e. lies within 45 degrees of e_s (with the 70 degree cone: e_d and e_s at most 115 degrees apart),
and left only when it no longer descends phi_s at all (160 degrees apart). In the band between the two the previous
leaf holds. Both branches keep d's descent guarantee (the cone), so the hysteresis changes which direction of d's
class is taken, never whether d descends. (An entry at 20 degrees still let the robot of ``paper_late_60`` re-enter
``0*0*`` every 2 s and stay blind for 16 s; at 45 it leaves the crate at once.)

A single objective (visibility only, precision only) uses the leaves ``1``, ``0*``, ``0*-*`` (saddle) and ``-``.
Outside the tree, ``no target`` means there is no estimate to plan for and ``hold`` that the operator holds the robot
(not tracking, E-STOP or teleoperation); the robot does not move autonomously in either. ``fault`` means the
controller refused a command it computed (non-finite, or outside the base's limits) and stopped the base instead.
The Lyapunov function V of a cycle is phi of the controller whose field sets the speed: d, except in the ``10*``
branch where it is phi_s|d.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from core.control import FieldSample, null_space_direction, sample_field, speed
from core.grid import GOAL, GridSpec


class Leaf(enum.Enum):
    """The decision-tree leaves (see the module docstring). Values are the paper's notation."""

    BOTH_CONVERGED = "11"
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
) -> Decision:
    """Evaluate the decision tree at world ``point`` (m).

    ``dominant`` is phi_d; ``subordinate`` phi_s on its own constraints (used for the null-space choice while d runs);
    ``subordinate_within`` phi_s|d. Both are None for a single objective. ``c`` is the gain of Eq. 3 (m/s),
    ``cone`` the half-angle (rad) of the equivalence class used, ``previous_velocity`` the last world velocity
    commanded (for saddle escape), ``previous_leaf`` the last cycle's leaf (for the hysteresis between ``0*0*`` and
    ``0*-``, see the module docstring; None counts as any leaf other than ``0*0*``).
    """
    d = dominant.sample(grid, point)
    single = subordinate is None
    if not d.reachable:
        return Decision(Leaf.BLOCKED if single else Leaf.DOMINANT_BLOCKED, (0.0, 0.0), None, d.phi, dominant.name)
    if d.at_goal:
        if single:
            return Decision(Leaf.CONVERGED, (0.0, 0.0), None, d.phi, dominant.name)
        assert subordinate_within is not None
        s = subordinate_within.sample(grid, point)
        if not s.reachable:
            return Decision(Leaf.SUBORDINATE_BLOCKED, (0.0, 0.0), None, s.phi, subordinate_within.name)
        if s.at_goal:
            return Decision(Leaf.BOTH_CONVERGED, (0.0, 0.0), None, s.phi, subordinate_within.name)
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
        kept = _keep_converged(grid, point, subordinate.labels, e_d, cone)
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


#: Entering ``0*0*`` needs its direction to descend phi_s at least this fraction of phi_s's steepest rate (within 45
#: degrees of it); staying in it needs more than 0 (see the module docstring).
NULL_SPACE_ENTRY = math.cos(math.radians(45.0))

#: The directions tried by ``_keep_converged``: this far apart (rad), from the dominant's steepest descent outwards.
_KEEP_STEP = math.radians(5.0)


def _keep_converged(
    grid: GridSpec, point: tuple[float, float], goals: np.ndarray, e_d: tuple[float, float], cone: float
) -> tuple[float, float] | None:
    """The unit vector within ``cone`` (rad) of ``e_d`` nearest it whose point one cell ahead of world ``point`` (m)
    is a goal cell of ``goals`` (int8 labels (ny, nx)), or None when every such step leaves the goal set."""
    steps = int(cone // _KEEP_STEP)
    for k in range(steps + 1):
        for sign in ((1,) if k == 0 else (1, -1)):
            turn = sign * k * _KEEP_STEP
            c, s = math.cos(turn), math.sin(turn)
            e = (c * e_d[0] - s * e_d[1], s * e_d[0] + c * e_d[1])
            ix, iy = grid.world_to_cell((point[0] + grid.resolution * e[0], point[1] + grid.resolution * e[1]))
            if grid.contains_cell(ix, iy) and goals[iy, ix] == GOAL:
                return e
    return None


DEFAULT_CONE = math.radians(70.0)
