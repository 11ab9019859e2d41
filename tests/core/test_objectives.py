"""Boundary conditions of the visibility and precision objectives and the subject-to mapping."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.geometry import kappa_field
from core.grid import FREE, GOAL, OBSTACLE, GridSpec
from core.objectives import (
    component_of,
    disc_mask,
    distance_to,
    distances_from,
    line_band_mask,
    lowest,
    precision_objective,
    visibility_objective,
)
from core.planner import Planner
from core.scene import Ordering, load_scene
from core.visibility import visible_from

G = GridSpec(shape=(20, 30), resolution=0.2)


def test_visibility_labels_follow_section_5():
    occupied = np.zeros(G.shape, bool)
    occupied[8:12, 14:16] = True  # a pillar casting a shadow
    cspace = occupied.copy()
    target = (1.0, 2.0)
    visible = visible_from(occupied, G, target)
    keepout = disc_mask(G, target, 0.5)
    obj = visibility_objective(cspace, visible, keepout, margin=0.4, resolution=G.resolution)
    labels = obj.labels
    assert labels.dtype == np.int8
    invisible = ~visible & ~cspace & ~keepout
    assert invisible.any()
    assert np.all(labels[invisible] == OBSTACLE)
    assert np.all(labels[cspace | keepout] == OBSTACLE)
    goals = labels == GOAL
    assert goals.any() and np.all(visible[goals])
    # Goals keep the margin from every invisible cell; visible cells inside the margin are free, not goals.
    assert distance_to(invisible, G.resolution)[goals].min() >= 0.4
    near_shadow = visible & ~keepout & (distance_to(invisible, G.resolution) < 0.4)
    assert near_shadow.any() and np.all(labels[near_shadow] == FREE)


def test_robot_in_shadow_is_released():
    occupied = np.zeros(G.shape, bool)
    occupied[:, 15] = True
    occupied[8:12, 15] = False
    cspace = occupied.copy()
    target = (1.0, 2.0)
    visible = visible_from(occupied, G, target)
    robot = (28, 1)  # far corner, in shadow
    assert not visible[robot[1], robot[0]]
    none = np.zeros(G.shape, bool)
    held = visibility_objective(cspace, visible, none, 0.2, G.resolution)
    released = visibility_objective(cspace, visible, none, 0.2, G.resolution, robot_cell=robot)
    assert held.labels[robot[1], robot[0]] == OBSTACLE
    assert released.labels[robot[1], robot[0]] == FREE
    # The whole shadow the robot stands in is free, so a path leads out of it; walls stay obstacles.
    shadow = component_of(~visible & ~cspace, robot)
    assert np.all(released.labels[shadow] == FREE)
    assert np.all(released.labels[cspace] == OBSTACLE)


def test_precision_goals_are_the_n_lowest_kappa_cells():
    cam, target = (0.5, 0.5), (4.0, 2.0)
    kappa, valid = kappa_field(G, cam, target)
    cspace = np.zeros(G.shape, bool)
    keep = disc_mask(G, target, 0.3)
    band = line_band_mask(G, cam, target, 0.1)
    disc = disc_mask(G, target, 0.8)
    obj = precision_objective(kappa, valid, cspace, keep, band, disc, n_goals=7)
    goals = obj.labels == GOAL
    assert goals.sum() == 7
    candidates = ~(keep | band | disc | ~valid)
    threshold = np.sort(kappa[candidates])[6]
    assert np.all(kappa[goals] <= threshold)
    assert np.all(obj.labels[band | disc] == OBSTACLE)
    # The band follows the line through camera and target, beyond the target too.
    ix, iy = G.world_to_cell((5.4, 2.6))
    assert band[iy, ix]


def test_precision_goals_stay_on_the_robots_side_of_the_band():
    cam, target = (0.5, 2.0), (5.5, 2.0)  # a horizontal singular line splits the grid
    kappa, valid = kappa_field(G, cam, target)
    cspace = np.zeros(G.shape, bool)
    none = np.zeros(G.shape, bool)
    band = line_band_mask(G, cam, target, 0.1)
    below = G.world_to_cell((3.0, 0.5))
    obj = precision_objective(kappa, valid, cspace, none, band, disc_mask(G, target, 0.6), 10, robot_cell=below)
    ys = np.nonzero(obj.labels == GOAL)[0]
    assert ys.size == 10 and ys.max() * G.resolution < 2.0


def test_subject_to_mapping_puts_precision_goals_inside_visibility_goals():
    scene = load_scene("paper_room")
    planner = Planner(scene)
    target = scene.subject.waypoints[-1]
    for ordering in Ordering:
        plan = planner.step(target, (2.6, 4.6), scene.obstacle_mask(), scene.planner.__class__(ordering=ordering), 0.0)
        if plan.subordinate_within is None:
            assert plan.subordinate is None
            continue
        dominant_goals = plan.dominant.labels == GOAL
        within = plan.subordinate_within.labels
        assert np.any(within == GOAL)
        # Everything outside the dominant's goal set is an obstacle of phi_s|d (Section 7's mapping).
        assert np.all(within[~dominant_goals] == OBSTACLE)
        assert np.all(dominant_goals[within == GOAL])


def test_precision_goals_among_equal_kappa_are_the_lowest_cell_indices():
    kappa = np.ones(G.shape)
    kappa[5, 5] = 0.5  # one strictly better cell, then a tie across the whole grid
    none = np.zeros(G.shape, bool)
    obj = precision_objective(kappa, ~none, none, none, none, none, n_goals=4)
    goals = np.flatnonzero(obj.labels == GOAL)
    assert sorted(goals) == sorted([5 * G.shape[1] + 5, 0, 1, 2])


def test_precision_goals_within_allowed_skip_better_cells_outside_it():
    cam, target = (0.5, 0.5), (4.0, 2.0)
    kappa, valid = kappa_field(G, cam, target)
    none = np.zeros(G.shape, bool)
    allowed = np.zeros(G.shape, bool)
    allowed[:, 20:] = True
    obj = precision_objective(kappa, valid, none, none, none, none, 5, allowed=allowed)
    goals = obj.labels == GOAL
    assert goals.sum() == 5 and np.all(allowed[goals])
    assert np.all(kappa[goals].max() <= kappa[allowed & ~goals & valid])
    assert np.all(obj.labels[~allowed] == OBSTACLE)


@pytest.mark.parametrize("robot", [(-1, -1), (-1, 5), (G.shape[1], 0), (10**9, 10**9)])
def test_a_robot_outside_the_grid_releases_nothing_and_wraps_to_no_cell(robot):
    occupied = np.zeros(G.shape, bool)
    occupied[:, 15] = True  # a wall: a robot "at" the last cell (a wrapped -1) would only reach the right half
    cam, target = (0.5, 0.5), (1.0, 2.0)
    kappa, valid = kappa_field(G, cam, target)
    none = np.zeros(G.shape, bool)
    band = line_band_mask(G, cam, target, 0.1)
    outside = precision_objective(kappa, valid, occupied, none, band, none, 6, robot_cell=robot)
    unplaced = precision_objective(kappa, valid, occupied, none, band, none, 6)
    np.testing.assert_array_equal(outside.labels, unplaced.labels)
    visible = visible_from(occupied, G, target)
    outside_v = visibility_objective(occupied, visible, none, 0.2, G.resolution, robot_cell=robot)
    unplaced_v = visibility_objective(occupied, visible, none, 0.2, G.resolution)
    np.testing.assert_array_equal(outside_v.labels, unplaced_v.labels)


def test_distances_from_and_disc_mask_agree():
    d = distances_from(G, (1.3, 2.1))
    assert d.shape == G.shape and d.min() >= 0
    np.testing.assert_array_equal(disc_mask(G, (1.3, 2.1), 0.7), d < 0.7)


@given(st.integers(0, 2**32 - 1), st.integers(1, 12), st.integers(1, 12), st.integers(-2, 40), st.integers(1, 6))
@settings(max_examples=200, deadline=None)
def test_lowest_is_the_stable_sorts_first_n(seed, nx, ny, n, distinct):
    rng = np.random.default_rng(seed)
    values = rng.integers(0, distinct, (ny, nx)).astype(float) * 0.37  # few distinct values: ties everywhere
    eligible = rng.random((ny, nx)) < 0.7
    cells = np.flatnonzero(eligible)
    expected = cells[np.argsort(values.ravel()[cells], kind="stable")][: max(n, 0)]
    assert sorted(lowest(values, eligible, n)) == sorted(expected)


def test_a_robot_deep_inside_configuration_space_gets_a_way_out():
    # An obstacle put beside the robot (two_rooms_occluder's panel) leaves it three cells deep in configuration
    # space: freeing its own cell alone left it walled in ("--" for the rest of the run).
    from core.objectives import component_of, visibility_objective, way_out

    cspace = np.zeros((12, 12), dtype=bool)
    cspace[3:9, 3:9] = True
    visible = np.ones((12, 12), dtype=bool)
    keepout = np.zeros((12, 12), dtype=bool)
    robot = (5, 5)
    path, outside = way_out(cspace, robot)
    assert path[5, 5] and not cspace[outside[1], outside[0]] and int(path.sum()) == 3
    labels = visibility_objective(cspace, visible, keepout, 0.0, 1.0, robot_cell=robot).labels
    free = labels != 1
    assert (component_of(free, robot) & (labels == 2)).any()
    assert labels[3:9, 3:9][~path[3:9, 3:9]].min() == 1  # the rest of the region stays blocked
