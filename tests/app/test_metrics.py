"""``metrics.kappa_percentile`` (the README's headline figure) against a brute-force count over every cell, cell by
cell from the scalar definitions (``geometry.kappa``, ``visibility.line_of_sight``, a flood fill of its own), and its
keep-out rule against the planner's."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from support import grazes_a_corner

from app.metrics import kappa_percentile
from core.geometry import NoFix, kappa
from core.scene import PlannerSpec, Scene, load_scene
from core.visibility import line_of_sight, visible_from

SCENE = load_scene("paper_room")
#: Relative slack for the reference's rank: the field and the scalar kappa round differently, so mirror cells of
#: equal kappa may fall either side of the robot's by an ulp.
KAPPA_RTOL = 1e-9


def _flood(passable: np.ndarray, start: tuple[int, int]) -> set[tuple[int, int]]:
    """The 4-connected cells (ix, iy) of ``passable`` reachable from ``start`` (empty if it is blocked or outside)."""
    ny, nx = passable.shape
    ix, iy = start
    if not (0 <= ix < nx and 0 <= iy < ny and passable[iy, ix]):
        return set()
    seen = {start}
    todo = deque([start])
    while todo:
        x, y = todo.popleft()
        for nb in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if 0 <= nb[0] < nx and 0 <= nb[1] < ny and passable[nb[1], nb[0]] and nb not in seen:
                seen.add(nb)
                todo.append(nb)
    return seen


def reference(
    scene: Scene, spec: PlannerSpec, robot_xy: tuple[float, float], target: tuple[float, float]
) -> tuple[int, int, int, bool]:
    """``(n, below, at_most, counted)`` by brute force on the scene's own map: ``n`` cells allowed and reachable,
    how many have kappa clearly below / at most the robot cell's, and whether the robot's cell is among them."""
    grid = scene.grid
    occupied = scene.obstacle_mask()
    cspace = scene.cspace_mask(occupied)
    robot_cell = grid.world_to_cell(robot_xy)
    reach = _flood(~cspace, robot_cell)
    if not reach:
        reach = {(ix, iy) for iy in range(grid.shape[0]) for ix in range(grid.shape[1]) if not cspace[iy, ix]}
    rx, ry = grid.cell_center(*robot_cell)
    keep = min(scene.subject.radius + scene.robot.radius, math.hypot(rx - target[0], ry - target[1]))
    (cx, cy), (tx, ty) = scene.camera.position, target
    norm = math.hypot(tx - cx, ty - cy)
    half_band = max(spec.singular_band, grid.resolution * math.sqrt(0.5))
    kappas: dict[tuple[int, int], float] = {}
    for ix, iy in reach:
        x, y = grid.cell_center(ix, iy)
        to_target = math.hypot(x - tx, y - ty)
        if to_target < keep or to_target < spec.clearance:
            continue
        if norm > 0.0 and abs((x - cx) * (ty - cy) - (y - cy) * (tx - cx)) / norm <= half_band:
            continue
        # A sight line through a cell corner is ambiguous: the exact traversal and the scalar test may differ there
        # (tests/core/test_visibility.py checks that they differ nowhere else), so there the planner's answer counts.
        if grazes_a_corner(grid, np.array((x, y)), np.array(target)):
            sees = bool(visible_from(occupied, grid, target)[iy, ix])
        else:
            sees = line_of_sight(occupied, grid, (x, y), target)
        if occupied[iy, ix] or not sees:
            continue
        try:
            kappas[(ix, iy)] = kappa(scene.camera.position, (x, y), target)
        except NoFix:
            continue
    counted = robot_cell in kappas
    if not counted:
        return len(kappas), len(kappas), len(kappas), False
    mine = kappas[robot_cell]
    below = sum(k < mine * (1.0 - KAPPA_RTOL) for k in kappas.values())
    at_most = sum(k <= mine * (1.0 + KAPPA_RTOL) for k in kappas.values()) - 1  # the robot's own cell
    return len(kappas), below, at_most, True


def check(spec: PlannerSpec, robot_xy: tuple[float, float], target: tuple[float, float]) -> float:
    """kappa_percentile agrees with the reference on the count and, within the kappa slack, the rank."""
    pct, n = kappa_percentile(SCENE, spec, SCENE.obstacle_mask(), robot_xy, target)
    n_ref, below, at_most, counted = reference(SCENE, spec, robot_xy, target)
    assert n == n_ref
    if not counted or n == 0:
        assert pct == 1.0
    else:
        assert below / n <= pct <= at_most / n
    return pct


span = st.floats(0.0, 21 * 0.3, exclude_max=True, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    robot=st.tuples(span, span),
    target=st.tuples(span, span),
    clearance=st.floats(0.0, 3.0),
    band=st.floats(0.0, 1.0),
)
def test_kappa_percentile_is_the_rank_among_allowed_reachable_cells(robot, target, clearance, band):
    check(replace(SCENE.planner, clearance=clearance, singular_band=band), robot, target)


def test_a_good_and_a_bad_cell_on_the_paper_room():
    """Fixed points so the property above is not only exercised on whatever hypothesis drew: a robot far off the
    singular line ranks near the best, one right beside the line ranks among the worst."""
    target = (4.8, 4.5)
    good = check(SCENE.planner, (2.1, 4.2), target)  # (1.5, 3.9) was 0.49 before the c-space grew by half a cell
    assert good < 0.5
    bad = check(SCENE.planner, (2.4, 1.65), target)  # just beside the stationary camera's ray to the target
    assert bad > good


def test_keep_out_disc_shrinks_to_the_robot_as_in_the_planner():
    """A robot inside the person's nominal keep-out disc (0.71 m) but outside a small clearance disc still stands on
    an allowed cell: the planner shrinks the disc to leave the robot's cell out, and so must the ranking (a fixed
    radius gave 1.0, 'not among the allowed cells')."""
    spec = replace(SCENE.planner, clearance=0.2)
    target = (4.35, 3.45)
    robot = (3.75, 3.45)  # 0.6 m from the person, off the camera's ray
    assert math.dist(robot, target) < SCENE.subject.radius + SCENE.robot.radius
    assert check(spec, robot, target) < 1.0


def test_blocked_or_outside_robot_ranks_worst():
    wall_cell = (0.5, 2.25)  # inside the box at cells x 1-3, y 7-9
    assert check(SCENE.planner, wall_cell, (4.8, 4.5)) == 1.0
    pct, n = kappa_percentile(SCENE, SCENE.planner, SCENE.obstacle_mask(), (-5.0, 40.0), (4.8, 4.5))
    assert pct == 1.0 and n > 0
