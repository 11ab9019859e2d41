"""Every leaf of the subject-to decision tree (core/compose.py), on hand-made fields with known gradients."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.compose import DEFAULT_CONE, NULL_SPACE_ENTRY, KappaDescent, Leaf, SolvedObjective, decide
from core.geometry import kappa, kappa_field
from core.grid import FREE, GOAL, GridSpec

G = GridSpec(shape=(10, 10), resolution=1.0)
XS, YS = np.meshgrid(np.arange(10), np.arange(10))
P = (4.5, 4.5)  # a cell centre, so samples sit exactly on the cell


def objective(v: np.ndarray, goal_cells=()) -> SolvedObjective:
    labels = np.full(G.shape, FREE, dtype=np.int8)
    for ix, iy in goal_cells:
        labels[iy, ix] = GOAL
    return SolvedObjective("o", labels, v.astype(np.float64))


def ramp(dx: float, dy: float) -> np.ndarray:
    """v rising along (dx, dy): phi descends that way."""
    return np.clip(0.3 + 0.05 * (dx * XS + dy * YS), 1e-3, 1.0)


EAST, NORTH, WEST = ramp(1, 0), ramp(0, 1), ramp(-1, 0)
FLAT = np.full(G.shape, 0.4)
ZERO = np.zeros(G.shape)
HERE = [(4, 4), (5, 4), (4, 5), (5, 5), (3, 3), (3, 4), (4, 3), (5, 3), (3, 5)]


def run(dominant, subordinate=None, within=None, previous=None, previous_leaf=None, kappa_descent=None, at=P):
    return decide(G, at, dominant, subordinate, within, c=0.6, cone=DEFAULT_CONE, previous_velocity=previous,
                  previous_leaf=previous_leaf, kappa_descent=kappa_descent)


def toward(degrees: float) -> SolvedObjective:
    """A subordinate whose phi descends at ``degrees`` from east."""
    a = math.radians(degrees)
    return objective(ramp(math.cos(a), math.sin(a)))


def direction(d) -> tuple[float, float]:
    n = math.hypot(*d.velocity)
    return (d.velocity[0] / n, d.velocity[1] / n)


def test_single_running_is_steepest_descent_at_c_sqrt_phi():
    d = run(objective(EAST))
    assert d.leaf is Leaf.RUNNING
    assert direction(d) == pytest.approx((1.0, 0.0))
    phi = 1 - EAST[4, 4]
    assert math.hypot(*d.velocity) == pytest.approx(0.6 * math.sqrt(phi))
    assert d.lyapunov == pytest.approx(phi)


def test_single_converged_blocked_and_saddle():
    assert run(objective(EAST, HERE)).leaf is Leaf.CONVERGED
    assert run(objective(ZERO)).leaf is Leaf.BLOCKED
    saddle = run(objective(FLAT), previous=(0.1, -0.2))
    assert saddle.leaf is Leaf.DOMINANT_SADDLE
    assert saddle.velocity == (0.1, -0.2)  # K*-: the previous command is reused


def test_both_converged():
    assert run(objective(EAST, HERE), objective(NORTH), objective(NORTH, HERE)).leaf is Leaf.BOTH_CONVERGED


def test_subordinate_runs_within_dominant_goal_set():
    d = run(objective(EAST, HERE), objective(WEST), objective(NORTH))
    assert d.leaf is Leaf.SUBORDINATE_RUNNING
    assert direction(d) == pytest.approx((0.0, 1.0))  # phi_s|d, not the unconstrained phi_s
    assert d.lyapunov == pytest.approx(1 - NORTH[4, 4])


def test_subordinate_saddle_reuses_previous_command():
    d = run(objective(EAST, HERE), objective(WEST), objective(FLAT), previous=(0.0, 0.3))
    assert d.leaf is Leaf.SUBORDINATE_SADDLE and d.velocity == (0.0, 0.3)


def test_subordinate_blocked_holds_still():
    d = run(objective(EAST, HERE), objective(NORTH), objective(ZERO))
    assert d.leaf is Leaf.SUBORDINATE_BLOCKED and d.velocity == (0.0, 0.0)


def test_both_running_picks_subordinate_direction_inside_the_cone():
    diagonal = ramp(1, 1)  # subordinate descends north-east: 45 degrees from the dominant's east
    d = run(objective(EAST), objective(diagonal), objective(NORTH))
    assert d.leaf is Leaf.BOTH_RUNNING
    assert direction(d) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)))
    assert d.descent == pytest.approx((1.0, 0.0))  # the base must still descend the dominant
    assert math.hypot(*d.velocity) == pytest.approx(0.6 * math.sqrt(1 - EAST[4, 4]))  # dominant's speed


def test_both_running_clips_to_the_cone_edge():
    d = run(objective(EAST), objective(NORTH), objective(NORTH))
    assert d.leaf is Leaf.BOTH_RUNNING
    assert direction(d) == pytest.approx((math.cos(DEFAULT_CONE), math.sin(DEFAULT_CONE)))


def test_dominant_only_when_subordinate_opposes():
    d = run(objective(EAST), objective(WEST), objective(NORTH))
    assert d.leaf is Leaf.DOMINANT_ONLY
    assert direction(d) == pytest.approx((1.0, 0.0))


def test_dominant_only_when_subordinate_has_no_direction():
    assert run(objective(EAST), objective(ZERO), objective(NORTH)).leaf is Leaf.DOMINANT_ONLY


def test_dominant_saddle_and_blocked_in_composition():
    d = run(objective(FLAT), objective(NORTH), objective(NORTH), previous=(-0.1, 0.0))
    assert d.leaf is Leaf.DOMINANT_SADDLE and d.velocity == (-0.1, 0.0)
    assert run(objective(ZERO), objective(NORTH), objective(NORTH)).leaf is Leaf.DOMINANT_BLOCKED


def test_dominant_running_keeps_a_converged_subordinate_converged():
    # phi_d descends north-east; phi_s's goals are the row through the robot (iy = 4), so one cell north-east leaves
    # them. The direction chosen is the one of d's class nearest north-east that stays in the row.
    row = [(ix, 4) for ix in range(10)]
    dominant = objective(ramp(1, 1))
    d = run(dominant, objective(NORTH, row), objective(NORTH, row))
    assert d.leaf is Leaf.DOMINANT_KEEPS_SUBORDINATE and d.leaf.moving
    e = direction(d)
    steepest = (math.sqrt(0.5), math.sqrt(0.5))
    assert e[0] * steepest[0] + e[1] * steepest[1] >= math.cos(DEFAULT_CONE)  # in d's equivalence class
    assert math.floor(P[1] + e[1]) == 4  # the next cell is still one of s's goals
    assert e[1] > 0.0 and math.atan2(e[1], e[0]) > math.radians(20.0)  # as near d's descent as that allows
    assert math.hypot(*d.velocity) == pytest.approx(0.6 * math.sqrt(1 - ramp(1, 1)[4, 4]))
    # s converged on a single cell: every step of d's class leaves it, so d runs alone.
    assert run(dominant, objective(NORTH, [(4, 4)]), objective(NORTH, [(4, 4)])).leaf is Leaf.DOMINANT_ONLY


def test_a_chattering_subordinate_holds_the_leaf():
    # The subordinate's descent swings between 150 and 165 degrees from the dominant's (a watershed of phi_d, as
    # beside the crate in paper_late_60). Without the hysteresis the leaf alternated 0*0* / 0*- every cycle, and the
    # commanded direction flipped by 70 degrees; with it, the tree leaves 0*0* once and holds 0*-.
    for start in (Leaf.BOTH_RUNNING, Leaf.DOMINANT_ONLY, None):
        leaf, leaves = start, []
        for degrees in [150.0, 165.0] * 5:
            leaf = run(objective(EAST), toward(degrees), objective(NORTH), previous_leaf=leaf).leaf
            leaves.append(leaf)
        assert set(leaves[1:]) == {Leaf.DOMINANT_ONLY}, (start, leaves)
    # Between the thresholds the previous leaf holds; outside them the tree decides as without memory.
    assert run(objective(EAST), toward(140.0), objective(NORTH), previous_leaf=Leaf.BOTH_RUNNING).leaf \
        is Leaf.BOTH_RUNNING
    assert run(objective(EAST), toward(140.0), objective(NORTH), previous_leaf=Leaf.DOMINANT_ONLY).leaf \
        is Leaf.DOMINANT_ONLY
    assert run(objective(EAST), toward(90.0), objective(NORTH), previous_leaf=Leaf.DOMINANT_ONLY).leaf \
        is Leaf.BOTH_RUNNING


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-180.0, 180.0), min_size=2, max_size=12))
def test_the_hysteresis_switches_only_past_its_thresholds(angles):
    leaf = None
    for degrees in angles:
        d = run(objective(EAST), toward(degrees), objective(NORTH), previous_leaf=leaf)
        assert d.leaf in (Leaf.BOTH_RUNNING, Leaf.DOMINANT_ONLY)
        e = direction(d)
        assert e[0] >= math.cos(DEFAULT_CONE) - 1e-9  # always in the dominant's class
        e_s = toward(degrees).sample(G, P).descent  # the field's own (the ramp is clipped, the sample bicubic)
        assert e_s is not None
        descends_s = e[0] * e_s[0] + e[1] * e_s[1]
        if d.leaf is Leaf.BOTH_RUNNING:
            assert descends_s > 0.0
            if leaf is not Leaf.BOTH_RUNNING:
                assert descends_s >= NULL_SPACE_ENTRY - 1e-9  # entered only on a strong enough descent of phi_s
        elif leaf is Leaf.BOTH_RUNNING:
            assert abs(degrees) >= 90.0 + math.degrees(DEFAULT_CONE) - 1e-6  # left only when no descent remains
        leaf = d.leaf


CAMERA, TARGET = (0.5, 0.5), (5.0, 9.0)
EVERYWHERE = [(ix, iy) for ix in range(10) for iy in range(10)]


def outside_disc(radius: float) -> np.ndarray:
    return np.hypot(XS + 0.5 - TARGET[0], YS + 0.5 - TARGET[1]) >= radius


def test_a_converged_robot_descends_kappa_inside_the_goal_set():
    descent = KappaDescent(CAMERA, TARGET, outside_disc(2.0), 0.7)
    d = run(objective(EAST, EVERYWHERE), kappa_descent=descent)
    assert d.leaf is Leaf.KAPPA_DESCENT and d.leaf.moving and d.running == "kappa"
    assert d.lyapunov == pytest.approx(kappa(CAMERA, P, TARGET))
    e = direction(d)
    ahead = (P[0] + 0.01 * e[0], P[1] + 0.01 * e[1])
    assert kappa(CAMERA, ahead, TARGET) < kappa(CAMERA, P, TARGET)
    # Within d and s|d's goal sets both: 11 descends too, and holds where the goal set is the robot's cell alone.
    both = run(objective(EAST, EVERYWHERE), objective(NORTH), objective(NORTH, EVERYWHERE), kappa_descent=descent)
    assert both.leaf is Leaf.KAPPA_DESCENT
    # A goal set of the robot's cell alone: it moves inside that cell, then settles at its edge.
    for objectives, settled in (((objective(EAST, HERE[:1]),), Leaf.CONVERGED),
                                ((objective(EAST, EVERYWHERE), objective(NORTH), objective(NORTH, HERE[:1])),
                                 Leaf.BOTH_CONVERGED)):
        _, end, leaf = descend(objectives, descent)
        assert leaf is settled and G.world_to_cell(end) == (4, 4)
    # Without a KappaDescent (the paper's tree), a converged robot holds still.
    assert run(objective(EAST, EVERYWHERE)).leaf is Leaf.CONVERGED


def descend(objectives, descent, dt=0.05):
    """Integrate the kinematic law from P until the kappa descent settles: (kappa values, end point, settled leaf)."""
    p, values = np.array(P), []
    for _ in range(2000):
        d = run(*objectives, kappa_descent=descent, at=(float(p[0]), float(p[1])))
        if d.leaf is not Leaf.KAPPA_DESCENT:
            return values, (float(p[0]), float(p[1])), d.leaf
        values.append(d.lyapunov)
        p = p + dt * np.asarray(d.velocity)
    pytest.fail("the descent never settled")


def test_the_kappa_descent_never_raises_kappa_and_ends_near_the_best_admissible_cell():
    admissible = outside_disc(2.0)
    values, end, leaf = descend((objective(EAST, EVERYWHERE),), KappaDescent(CAMERA, TARGET, admissible, 0.7))
    assert leaf is Leaf.CONVERGED and len(values) > 10
    p = np.array(end)
    assert all(b <= a * (1 + 1e-9) for a, b in itertools.pairwise(values))
    ix, iy = G.world_to_cell((float(p[0]), float(p[1])))
    assert admissible[iy, ix]
    k, valid = kappa_field(G, CAMERA, TARGET)
    best = float(k[admissible & valid].min())
    assert kappa(CAMERA, (float(p[0]), float(p[1])), TARGET) <= 1.02 * best


def test_every_leaf_has_a_test():
    """A new leaf must come with a test above: this list is the tree."""
    covered = {
        Leaf.BOTH_CONVERGED, Leaf.KAPPA_DESCENT, Leaf.SUBORDINATE_RUNNING, Leaf.SUBORDINATE_SADDLE,
        Leaf.SUBORDINATE_BLOCKED,
        Leaf.BOTH_RUNNING, Leaf.DOMINANT_KEEPS_SUBORDINATE, Leaf.DOMINANT_ONLY, Leaf.DOMINANT_SADDLE,
        Leaf.DOMINANT_BLOCKED, Leaf.CONVERGED, Leaf.RUNNING, Leaf.BLOCKED, Leaf.NO_TARGET, Leaf.HOLD,
        Leaf.FAULT,  # tested in tests/core/test_controller.py
    }
    assert covered == set(Leaf)

