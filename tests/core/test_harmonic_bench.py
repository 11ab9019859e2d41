"""Tests of the harmonic benchmark's helpers: accuracy columns, the changed maps, the pyamg anchor's absence."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from app.benchmarks.harmonic import accuracy, add_obstacle, goal_connected, move_goal, pyamg_v, reference_v, rooms_map
from core import harmonic
from core.errors import ViewpointError
from core.grid import FREE, GOAL, OBSTACLE


def corridor() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    labels = np.array([[2, 0, 0, 0, 1, 0]], dtype=np.int8)  # the last cell is cut off from the goal
    return labels, reference_v(labels), goal_connected(labels)


def test_accuracy_of_the_direct_solve_is_perfect():
    _, ref, connected = corridor()
    assert connected.tolist() == [[False, True, True, True, False, False]]
    assert accuracy(ref, ref, connected) == {"error_decades": 0.0, "nonpositive_cells": 0, "stuck_cells": 0}


def test_accuracy_counts_errors_nonpositive_and_stuck_cells():
    _, ref, connected = corridor()
    v = ref.copy()
    v[0, 1] *= 2.0  # 0.3 decades off, still below the goal and above its other neighbour
    assert accuracy(v, ref, connected)["error_decades"] == pytest.approx(np.log10(2.0))
    v = ref.copy()
    v[0, 3] = -1.0
    row = accuracy(v, ref, connected)
    assert row["nonpositive_cells"] == 1 and row["stuck_cells"] == 0 and np.isfinite(row["error_decades"])
    v = ref.copy()
    v[0, 2] = v[0, 1]  # a plateau: cell 2 has no strictly larger neighbour
    assert accuracy(v, ref, connected)["stuck_cells"] == 1
    v = ref.copy()
    v[0, 3] = np.nan
    row = accuracy(v, ref, connected)
    assert row["nonpositive_cells"] == 1 and row["stuck_cells"] == 1 and np.isfinite(row["error_decades"])


def test_changed_maps_change_what_they_say():
    labels = rooms_map(64)
    moved = move_goal(labels, 0, 1)
    assert (moved == GOAL).sum() == (labels == GOAL).sum() and not np.array_equal(moved, labels)
    blocked = add_obstacle(labels)  # the centre of this map is a wall: the block goes beside it
    added = (blocked == OBSTACLE) & (labels != OBSTACLE)
    assert added.sum() == 9 and (labels[added] == FREE).all()
    assert (blocked != labels).sum() == 9
    walled = np.ones((5, 5), dtype=np.int8)
    assert np.array_equal(add_obstacle(walled), walled)


def test_pyamg_anchor_matches_the_direct_solve_where_v_is_large():
    labels = rooms_map(64)
    ref = reference_v(labels)
    v = pyamg_v(labels)
    big = ref > 1e-3
    assert np.max(np.abs(v[big] - ref[big]) / ref[big]) < 1e-5


def test_missing_pyamg_is_a_one_line_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyamg", None)  # makes ``import pyamg`` raise ImportError
    with pytest.raises(ViewpointError, match="pip install pyamg"):
        pyamg_v(rooms_map(16))


def test_warm_rows_carry_their_cold_anchor_and_accuracy():
    from app.benchmarks.harmonic import _warm_rows

    rows = _warm_rows("rooms", 128, rooms_map(128), 1, "multigrid")  # big enough for local sweeps (1/16 rule)
    assert [r["name"] for r in rows] == [
        "harmonic warm multigrid (goal moved 1 cell) rooms 128",
        "harmonic warm multigrid (obstacle added) rooms 128",
    ]
    for row in rows:
        assert row["converged"] and row["cycles"] <= row["cold_cycles"] and row["local_cells"] > 0
        assert 0 < row["ratio_vs_cold"] < np.inf and 0 < row["cpu_ratio_vs_cold"] < np.inf
        assert row["error_decades"] < 1e-6 and row["nonpositive_cells"] == 0 and row["stuck_cells"] == 0
        assert row["box_cycles"] >= 0 and row["box_cells"] >= 0
        assert row["seed_error_decades"] > row["error_decades"]
        assert 0 < row["cold_cycles_to_seed_error"] <= row["cold_cycles"]


def test_cycles_to_an_error_is_the_first_cold_iterate_within_it():
    from app.benchmarks.harmonic import _cycles_to

    labels = rooms_map(64)
    ref = reference_v(labels)
    connected = goal_connected(labels)
    errors = [accuracy(harmonic.solve(labels, max_cycles=k).v, ref, connected)["error_decades"] for k in range(8)]
    for target in (errors[2], 0.5 * (errors[3] + errors[4]), errors[6]):
        got = _cycles_to(labels, ref, connected, target, 20)
        assert errors[got] <= target and errors[got - 1] > target
    assert _cycles_to(labels, ref, connected, 0.0, 5) == 5  # never within: the bound
