"""Choosing the better side of the singular line (issue 10, item 7): the comparison against a plain reference, and
closed loops in blind_side where the far side is clearly better (the robot crosses, far from the person) and where it
is not (it stays)."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.compose import DEFAULT_CONE, decide
from core.geometry import kappa_field
from core.grid import GridSpec
from core.objectives import CROSSING_CLEARANCE, SIDE_FACTOR, choose_side, line_band_mask
from core.planner import Planner
from core.scene import Ordering, Scene, load_scene

BLIND = load_scene("blind_side")
PERSON = (3.0, 4.5)  # where blind_side's person stops


def reference_best(grid, camera, target, robot_cell, kappa, scored, passable, band, clearance):
    """(own best, far best) by a breadth-first search over passable cells, the near band blocked, and sides by the
    sign of the cross product at each cell centre."""
    ny, nx = grid.shape
    (cx, cy), (tx, ty) = camera, target

    def left(ix, iy):
        x, y = grid.cell_center(ix, iy)
        return (tx - cx) * (y - cy) - (ty - cy) * (x - cx) >= 0.0

    def near(ix, iy):
        x, y = grid.cell_center(ix, iy)
        return band[iy, ix] and math.hypot(x - tx, y - ty) < clearance + CROSSING_CLEARANCE

    rx, ry = robot_cell
    seen = {robot_cell}
    queue = deque([robot_cell])
    while queue:
        ix, iy = queue.popleft()
        for jx, jy in ((ix + 1, iy), (ix - 1, iy), (ix, iy + 1), (ix, iy - 1)):
            if 0 <= jx < nx and 0 <= jy < ny and (jx, jy) not in seen and passable[jy, jx] and not near(jx, jy):
                seen.add((jx, jy))
                queue.append((jx, jy))
    own = left(rx, ry)
    best = {True: math.inf, False: math.inf}
    for ix, iy in seen:
        if scored[iy, ix]:
            same = left(ix, iy) == own
            best[same] = min(best[same], float(kappa[iy, ix]))
    return best[True], best[False]


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    target=st.tuples(st.floats(0.5, 3.5), st.floats(0.5, 2.5)),
    robot=st.tuples(st.integers(0, 19), st.integers(0, 14)),
    walls=st.integers(0, 60),
)
def test_the_side_choice_compares_the_best_reachable_kappa_of_each_side(seed, target, robot, walls):
    grid = GridSpec((15, 20), 0.2)
    rng = np.random.default_rng(seed)
    camera = (0.3, 0.3)
    occupied = np.zeros(grid.shape, dtype=bool)
    occupied[rng.integers(0, 15, walls), rng.integers(0, 20, walls)] = True
    kappa, valid = kappa_field(grid, camera, target)
    band = line_band_mask(grid, camera, target, 0.15)
    scored = valid & ~occupied & ~band & (rng.random(grid.shape) < 0.7)  # any scored set: a visibility stand-in
    passable = ~occupied
    clearance = 0.6
    side = choose_side(grid, camera, target, robot, kappa, scored, passable, band, clearance)
    own, far = reference_best(grid, camera, target, robot, kappa, scored, passable, band, clearance)
    assert side.best == (own, far)
    assert side.crossing == (far * SIDE_FACTOR < own)
    assert not (side.goal_side & band).any() or (math.isinf(own) and math.isinf(far))
    if side.crossing:
        near = band & ~side.band  # the opened gate is far from the person
        xs, ys = grid.cell_centers()
        assert (np.hypot(xs - target[0], ys - target[1])[near] >= clearance + CROSSING_CLEARANCE).all()
    # Goals lie on the chosen side only: the far one when crossing, else the robot's own.
    if not (math.isinf(own) and math.isinf(far)):
        xs, ys = grid.cell_centers()
        left = (target[0] - camera[0]) * (ys - camera[1]) - (target[1] - camera[1]) * (xs - camera[0]) >= 0.0
        robot_left = bool(left[robot[1], robot[0]])
        assert (left[side.goal_side] == (robot_left != side.crossing)).all()


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_kappa_map_with_no_scored_cell_keeps_every_goal(bad):
    grid = GridSpec((10, 10), 0.2)
    kappa = np.full(grid.shape, bad)
    none = np.zeros(grid.shape, dtype=bool)
    side = choose_side(grid, (0.1, 0.1), (1.5, 1.5), (8, 2), kappa, none, ~none, none, 0.5)
    assert not side.crossing and side.goal_side.all() and side.best == (math.inf, math.inf)


def still_person(scene: Scene, ordering: Ordering, panel: bool = True) -> Scene:
    obstacles = scene.obstacles if panel else tuple(o for o in scene.obstacles if o.name != "panel")
    return dataclasses.replace(
        scene,
        obstacles=obstacles,
        subject=dataclasses.replace(scene.subject, waypoints=(PERSON,), start_delay=0.0),
    ).with_planner(ordering=ordering)


def drive(scene: Scene, seconds: float = 60.0, dt: float = 0.1) -> list[tuple[float, float]]:
    """The paper's kinematic law p' = c sqrt(phi) e for a still person, re-planned every other step."""
    planner = Planner(scene)
    occupied = scene.obstacle_mask()
    p = scene.robot.start
    path = [p]
    previous, leaf, plan = None, None, None
    for k in range(int(seconds / dt)):
        if k % 2 == 0:
            plan = planner.step(PERSON, p, occupied, scene.planner, k * dt)
        assert plan is not None
        d = decide(scene.grid, p, plan.dominant, plan.subordinate, plan.subordinate_within, scene.planner.c,
                   DEFAULT_CONE, previous, leaf, plan.kappa_descent)
        previous, leaf = d.velocity, d.leaf
        p = (p[0] + dt * d.velocity[0], p[1] + dt * d.velocity[1])
        path.append(p)
    return path


def side_of(point):
    (cx, cy), (tx, ty) = BLIND.camera.position, PERSON
    return (tx - cx) * (point[1] - cy) - (ty - cy) * (point[0] - cx) >= 0.0


@pytest.mark.parametrize("ordering", [Ordering.VISIBILITY_ONLY, Ordering.PRECISION_SUBJECT_TO_VISIBILITY])
def test_the_robot_crosses_to_the_clearly_better_side_far_from_the_person(ordering):
    scene = still_person(BLIND, ordering)
    grid = scene.grid
    path = drive(scene)
    start, end = path[0], path[-1]
    assert side_of(start) != side_of(end), "the robot stayed on the side the panel hides the person from"
    # The far side won clearly: where the robot ends beats the best of the side it left by the factor.
    kappa, _ = kappa_field(grid, scene.camera.position, PERSON)
    final = float(kappa[grid.world_to_cell(end)[::-1]])
    assert final * SIDE_FACTOR < Planner(scene).step(PERSON, start, scene.obstacle_mask(), scene.planner,
                                                     0.0).side.best[0]
    # It crossed once, and where it crossed is far from the person, never the band near them.
    flips = [(a, b) for a, b in itertools.pairwise(path) if side_of(a) != side_of(b)]
    assert len(flips) == 1
    crossing = flips[0][1]
    assert math.dist(crossing, PERSON) >= scene.planner.clearance + CROSSING_CLEARANCE - grid.resolution
    band = line_band_mask(grid, scene.camera.position, PERSON, scene.planner.singular_band)
    xs, ys = grid.cell_centers()
    near = band & (np.hypot(xs - PERSON[0], ys - PERSON[1]) < scene.planner.clearance + CROSSING_CLEARANCE)
    assert not any(near[grid.world_to_cell(p)[::-1]] for p in path)


@pytest.mark.parametrize("ordering,panel", [
    (Ordering.VISIBILITY_ONLY, False),  # no panel: the two sides mirror each other
    (Ordering.PRECISION_SUBJECT_TO_VISIBILITY, False),
    (Ordering.PRECISION_ONLY, True),  # the panel hides, but precision alone does not look
])
def test_the_robot_stays_on_its_side_when_the_other_is_not_clearly_better(ordering, panel):
    scene = still_person(BLIND, ordering, panel)
    path = drive(scene, seconds=40.0)
    assert all(side_of(p) == side_of(path[0]) for p in path)
    assert math.dist(path[0], path[-1]) > 0.5, "the robot never moved: the case tests nothing"
    plan = Planner(scene).step(PERSON, path[-1], scene.obstacle_mask(), scene.planner, 0.0)
    assert plan.side is not None and not plan.side.crossing
    own, far = plan.side.best
    assert far * SIDE_FACTOR >= own


def test_in_blind_side_the_orderings_give_different_runs_and_visibility_binds():
    """Issue 10 item 8 with the side choice on: precision alone stays where the panel hides the person (its kappa
    is as good as the far side's), the two subject-to orderings see them from across the line, by different ways."""
    from core.visibility import line_of_sight

    occupied = BLIND.obstacle_mask()
    paths = {o: drive(still_person(BLIND, o), seconds=40.0) for o in (
        Ordering.PRECISION_SUBJECT_TO_VISIBILITY, Ordering.VISIBILITY_SUBJECT_TO_PRECISION, Ordering.PRECISION_ONLY)}
    sees = {o: line_of_sight(occupied, BLIND.grid, path[-1], PERSON) for o, path in paths.items()}
    assert sees == {Ordering.PRECISION_SUBJECT_TO_VISIBILITY: True, Ordering.VISIBILITY_SUBJECT_TO_PRECISION: True,
                    Ordering.PRECISION_ONLY: False}
    for a, b in itertools.combinations(paths.values(), 2):
        assert max(math.dist(p, q) for p, q in zip(a, b, strict=True)) > 0.3  # different ways, not one path
