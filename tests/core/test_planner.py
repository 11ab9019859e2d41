"""The planner's caches change how fast it plans, never what it plans: a long-lived planner against a fresh one for
every step, and against the label maps built directly from the objectives' definitions."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import harmonic
from core.geometry import kappa_field
from core.grid import FREE, GOAL, LABEL_DTYPE, OBSTACLE
from core.objectives import (
    choose_side,
    disc_mask,
    line_band_mask,
    precision_objective,
    visibility_constraints,
    visibility_objective,
)
from core.planner import PLAN_TOL, Plan, Planner, PlannerInputError, _goal_connected_box
from core.scene import Ordering, load_scene
from core.visibility import visible_from

SCENE = load_scene("paper_room")
# Fields reused or warm-started agree with a fresh solve to the planner's relative tolerance, with room.
FIELD_RTOL = 100 * PLAN_TOL
# Two solves at harmonic.solve's own default tolerance (1e-8) agree to this, with room.
SOLVE_RTOL = 1e-6


def assert_same_plan(a: Plan, b: Plan) -> None:
    """Equal label maps, masks and sweeps-independent content; fields equal to the solver's tolerance."""
    assert [o.name for o in a.objectives] == [o.name for o in b.objectives]
    for oa, ob in zip(a.objectives, b.objectives, strict=True):
        np.testing.assert_array_equal(oa.labels, ob.labels, err_msg=oa.name)
        np.testing.assert_allclose(oa.v, ob.v, rtol=FIELD_RTOL, atol=0.0, err_msg=oa.name)
    for field in ("visible", "cspace", "kappa", "kappa_valid"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert a.target == b.target and a.ordering == b.ordering


def reference_labels(scene, target, robot_xy, occupied, spec) -> dict[str, np.ndarray]:
    """The label maps of every objective, built directly from the objectives' public definitions."""
    grid = scene.grid
    cspace = scene.cspace_mask(occupied)
    visible = visible_from(occupied, grid, target)
    robot_cell = grid.world_to_cell(robot_xy)
    keep = min(scene.subject.radius + scene.robot.radius, math.dist(grid.cell_center(*robot_cell), target))
    keepout = disc_mask(grid, target, keep)
    kappa, valid = kappa_field(grid, scene.camera.position, target)
    band = line_band_mask(grid, scene.camera.position, target, spec.singular_band)
    clearance = disc_mask(grid, target, spec.clearance)
    dom, sub = {
        Ordering.PRECISION_SUBJECT_TO_VISIBILITY: ("visibility", "precision"),
        Ordering.VISIBILITY_SUBJECT_TO_PRECISION: ("precision", "visibility"),
        Ordering.VISIBILITY_ONLY: ("visibility", None),
        Ordering.PRECISION_ONLY: ("precision", None),
    }[spec.ordering]
    # The side of the singular line: kappa compared where every objective of the ordering can hold.
    scored = ~(cspace | keepout | clearance | band | ~valid)
    if "visibility" in (dom, sub):
        scored &= visibility_constraints(cspace, visible, keepout, spec.visibility_margin, grid.resolution).goal_cells
    side = choose_side(grid, scene.camera.position, target, robot_cell, kappa, scored, ~(cspace | keepout), band,
                       spec.clearance)

    def build(name, allowed):
        if name == "visibility":
            return visibility_objective(cspace, visible, keepout, spec.visibility_margin, grid.resolution, allowed,
                                        robot_cell, side)
        return precision_objective(kappa, valid, cspace, keepout, band, clearance, spec.precision_goals, allowed,
                                   robot_cell, side)
    out = {dom: build(dom, None).labels}
    if sub is not None:
        out[sub] = build(sub, None).labels
        out[f"{sub}|{dom}"] = build(sub, out[dom] == GOAL).labels
    return out


def walk_inputs(n: int, seed: int):
    """A plan sequence as the pipeline gives it: a jittering, walking target, a moving robot, a map edit, settings
    and ordering changes, and repeated identical inputs."""
    rng = np.random.default_rng(seed)
    occupied = SCENE.obstacle_mask()
    target = np.array(SCENE.subject.waypoints[0], float)
    robot = np.array(SCENE.robot.start, float)
    spec = SCENE.planner
    orderings = list(Ordering)
    for k in range(n):
        if k % 5 != 4:  # every fifth plan repeats the previous inputs exactly
            target = np.clip(target + rng.normal(0, 0.08, 2), 0.4, 5.9)
            robot = np.clip(robot + rng.normal(0, 0.05, 2), 0.4, 5.9)
        if k == n // 2:
            occupied = occupied.copy()
            occupied[8:12, 10] = True  # an operator draws a wall
        if k % 7 == 6:
            spec = replace(spec, ordering=orderings[(k // 7) % 4], precision_goals=int(rng.integers(1, 12)))
        yield (float(target[0]), float(target[1])), (float(robot[0]), float(robot[1])), occupied, spec


def test_long_lived_planner_plans_as_a_fresh_one_and_as_the_definitions():
    planner = Planner(SCENE)
    reused = 0
    for target, robot, occupied, spec in walk_inputs(40, seed=1):
        plan = planner.step(target, robot, occupied, spec, 0.0)
        fresh = Planner(SCENE).step(target, robot, occupied, spec, 0.0)
        assert_same_plan(plan, fresh)
        expected = reference_labels(SCENE, target, robot, occupied, spec)
        assert {o.name: o.labels.tolist() for o in plan.objectives} == {k: v.tolist() for k, v in expected.items()}
        reused += sum(s == 0 for s in plan.sweeps.values())
    assert reused > 0, "no plan reused a field: the sequence does not exercise the cache"


@given(
    st.tuples(st.floats(0.0, 6.3), st.floats(0.0, 6.3)),
    st.tuples(st.floats(-1.0, 7.0), st.floats(-1.0, 7.0)),
    st.sampled_from(list(Ordering)),
)
@settings(max_examples=30, deadline=None)
def test_any_target_and_robot_plan_as_the_definitions_after_another_plan(target, robot, ordering):
    spec = replace(SCENE.planner, ordering=ordering)
    occupied = SCENE.obstacle_mask()
    planner = Planner(SCENE)
    planner.step(SCENE.subject.waypoints[1], SCENE.robot.start, occupied, spec, 0.0)  # leaves caches and seeds
    plan = planner.step(target, robot, occupied, spec, 0.0)
    expected = reference_labels(SCENE, target, robot, occupied, spec)
    for o in plan.objectives:
        np.testing.assert_array_equal(o.labels, expected[o.name], err_msg=o.name)


def test_identical_inputs_reuse_every_field_without_solving():
    planner = Planner(SCENE)
    args = (SCENE.subject.waypoints[2], SCENE.robot.start, SCENE.obstacle_mask(), SCENE.planner, 0.0)
    first = planner.step(*args)
    assert all(s > 0 for s in first.sweeps.values())
    again = planner.step(*args)
    assert set(again.sweeps.values()) == {0}
    for a, b in zip(first.objectives, again.objectives, strict=True):
        assert a.v is b.v


def test_an_edited_map_is_never_served_from_the_cache():
    planner = Planner(SCENE)
    target, robot = SCENE.subject.waypoints[0], SCENE.robot.start
    occupied = SCENE.obstacle_mask()
    before = planner.step(target, robot, occupied, SCENE.planner, 0.0)
    occupied[:, 12] = True  # edited in place, as a careless caller might
    after = planner.step(target, robot, occupied, SCENE.planner, 0.0)
    assert not np.array_equal(before.visible, after.visible)
    assert_same_plan(after, Planner(SCENE).step(target, robot, occupied, SCENE.planner, 0.0))


@pytest.mark.parametrize("robot", [(-5.0, -5.0), (1e300, 2.0), (6.5, 0.2)])
def test_a_robot_outside_the_map_is_planned_for(robot):
    plan = Planner(SCENE).step(SCENE.subject.waypoints[0], robot, SCENE.obstacle_mask(), SCENE.planner, 0.0)
    assert all((o.labels == GOAL).any() for o in plan.objectives)


@pytest.mark.parametrize(
    "field,value",
    [
        ("target", (math.nan, 1.0)),
        ("target", (1.0, math.inf)),
        ("target", (-math.inf, 1.0)),
        ("target", "here"),
        ("target", (1.0,)),
        ("target", None),
        ("robot_xy", (math.nan, math.nan)),
        ("robot_xy", (1e309, 0.0)),
        ("robot_xy", ("a", "b")),
    ],
)
def test_bad_positions_are_one_line_errors(field, value):
    args = {"target": (2.0, 2.0), "robot_xy": SCENE.robot.start} | {field: value}
    with pytest.raises(PlannerInputError, match=f"Planner.step: {field}") as err:
        Planner(SCENE).step(args["target"], args["robot_xy"], SCENE.obstacle_mask(), SCENE.planner, 0.0)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "occupied",
    [np.zeros((3, 3), bool), np.zeros(SCENE.grid.shape, np.uint8), np.zeros(SCENE.grid.shape[::-1] + (1,), bool)],
)
def test_a_map_that_does_not_fit_is_a_one_line_error(occupied):
    with pytest.raises(PlannerInputError, match="occupied must be bool"):
        Planner(SCENE).step((2.0, 2.0), SCENE.robot.start, occupied, SCENE.planner, 0.0)


@given(st.integers(0, 2**32 - 1), st.integers(1, 16), st.integers(1, 16), st.floats(0.0, 0.7), st.floats(0.0, 0.1))
@settings(max_examples=150, deadline=None)
def test_solving_the_goal_connected_box_is_solving_the_map(seed, nx, ny, walls, goals):
    rng = np.random.default_rng(seed)
    labels = np.where(rng.random((ny, nx)) < walls, OBSTACLE, FREE).astype(LABEL_DTYPE)
    labels[rng.random((ny, nx)) < goals] = GOAL
    whole = harmonic.solve(labels)
    box = _goal_connected_box(labels)
    if box is None:
        assert not (labels == GOAL).any() and not whole.v.any()
        return
    outside = np.ones(labels.shape, bool)
    outside[box] = False
    assert not whole.v[outside].any()  # nothing outside the box is reached from a goal
    assert (labels[box] == GOAL).sum() == (labels == GOAL).sum()
    inner = harmonic.solve(np.ascontiguousarray(labels[box]))
    np.testing.assert_allclose(inner.v, whole.v[box], rtol=SOLVE_RTOL, atol=0.0)


def test_a_box_is_tight_around_the_goals_component():
    labels = np.full((9, 12), OBSTACLE, dtype=LABEL_DTYPE)
    labels[2:5, 3:8] = FREE
    labels[3, 4] = GOAL
    labels[7, 1:11] = FREE  # a free corridor no goal reaches
    assert _goal_connected_box(labels) == (slice(2, 5), slice(3, 8))


@pytest.mark.parametrize("name", ["paper_room", "l_room", "two_rooms", "office"])
def test_planned_fields_equal_solving_the_whole_map(name):
    scene = load_scene(name)
    target = scene.subject.waypoints[-1]
    plan = Planner(scene).step(target, scene.robot.start, scene.obstacle_mask(), scene.planner, 0.0)
    for o in plan.objectives:
        np.testing.assert_allclose(o.v, harmonic.solve(o.labels).v, rtol=FIELD_RTOL, atol=0.0, err_msg=o.name)


def test_a_visible_region_keeps_only_the_cells_that_see_all_of_it():
    occupied = SCENE.obstacle_mask()
    target = (1.8, 4.5)
    outline = np.array([(target[0] + 0.25 * math.cos(a), target[1] + 0.25 * math.sin(a))
                        for a in np.linspace(0.0, 2 * math.pi, 8, endpoint=False)])
    alone = Planner(SCENE).step(target, SCENE.robot.start, occupied, SCENE.planner, 0.0)
    whole = Planner(SCENE).step(target, SCENE.robot.start, occupied, SCENE.planner, 0.0, visible_region=outline)
    expected = visible_from(occupied, SCENE.grid, target)
    for p in outline:
        expected &= visible_from(occupied, SCENE.grid, p)
    np.testing.assert_array_equal(whole.visible, expected)
    # Some cell sees the centre but an edge of the person is hidden from it: only the centre rule calls it visible.
    assert (alone.visible & ~whole.visible & ~alone.cspace).any()
    vis = next(o for o in whole.objectives if o.name == "visibility")
    assert not (vis.labels == GOAL)[~whole.visible].any()


def test_a_region_no_free_cell_sees_falls_back_to_the_target():
    occupied = SCENE.obstacle_mask().copy()
    occupied[:, 10] = True  # a wall across the room: no cell sees both sides
    target = (1.8, 4.5)
    behind_walls = np.array([(1.8, 4.0), (5.0, 4.5)])
    plan = Planner(SCENE).step(target, SCENE.robot.start, occupied, SCENE.planner, 0.0, visible_region=behind_walls)
    np.testing.assert_array_equal(plan.visible, visible_from(occupied, SCENE.grid, target))


@pytest.mark.parametrize(
    "region,match",
    [
        (np.array([[math.nan, 1.0]]), "must be finite"),
        (np.array([[1.0, math.inf]]), "must be finite"),
        (np.zeros((65, 2)), "at most 64"),
        ("corner", "must be \\(n, 2\\)"),
        (np.zeros(3), "must be \\(n, 2\\)"),
    ],
)
def test_a_bad_visible_region_is_a_one_line_error(region, match):
    with pytest.raises(PlannerInputError, match=f"visible_region {match}|visible_region.*{match}") as err:
        Planner(SCENE).step((2.0, 2.0), SCENE.robot.start, SCENE.obstacle_mask(), SCENE.planner, 0.0,
                            visible_region=region)
    assert "\n" not in str(err.value)
