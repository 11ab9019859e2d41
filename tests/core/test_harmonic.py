"""Tests of core.harmonic: agreement with a direct solve, descent on office maps, maximum principle, warm starts."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage as ndi
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from support import signatures_beyond_warmup

from app.benchmarks.harmonic import (
    add_obstacle,
    decades_error,
    goal_connected,
    move_goal,
    rects_map,
    reference_v,
    rooms_map,
)
from core import harmonic, harmonic_mg, harmonic_sor
from core.errors import ViewpointError
from core.grid import FREE, GOAL, OBSTACLE

# 8-neighbour offsets for greedy descent.
_OFFSETS = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)]


def best_neighbour(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every cell, the flat index and value of its 8-neighbour with the largest ``v`` (outside counts as -1)."""
    ny, nx = v.shape
    pad = np.pad(v, 1, constant_values=-1.0)
    iy, ix = np.mgrid[0:ny, 0:nx]
    best_val = np.full(v.shape, -np.inf)
    best_idx = np.zeros(v.shape, dtype=np.int64)
    for dy, dx in _OFFSETS:
        val = pad[1 + dy : 1 + dy + ny, 1 + dx : 1 + dx + nx]
        better = val > best_val
        best_val = np.where(better, val, best_val)
        best_idx = np.where(better, (iy + dy) * nx + (ix + dx), best_idx)
    return best_idx, best_val


def check_descent(labels: np.ndarray, v: np.ndarray) -> None:
    """Greedy 8-neighbour ascent of ``v`` (largest neighbour, strictly larger) from every goal-connected free cell."""
    start = goal_connected(labels)
    idx, val = best_neighbour(v)
    stuck = start & ~(val > v)
    assert not stuck.any(), f"{int(stuck.sum())} free cells have no strictly better neighbour"
    # Follow every path at once by pointer doubling; goals point at themselves.
    nxt = np.where(labels.ravel() == GOAL, np.arange(labels.size), idx.ravel())
    for _ in range(int(np.ceil(np.log2(labels.size))) + 1):
        nxt = nxt[nxt]
    ends = labels.ravel()[nxt[start.ravel()]]
    assert (ends == GOAL).all(), f"{int((ends != GOAL).sum())} descents do not reach a goal"


def check_range(field: harmonic.HarmonicField) -> None:
    for a in (field.phi, field.v):
        assert np.isfinite(a).all()
        assert a.min() >= 0.0 and a.max() <= 1.0


METHODS = ["multigrid", "sor"]


@pytest.fixture(scope="module")
def rooms256_ref():
    labels = rooms_map(256)
    return labels, reference_v(labels)


@pytest.fixture(scope="module")
def rooms256(rooms256_ref):
    labels, ref = rooms256_ref
    return labels, harmonic.solve(labels), ref


@pytest.fixture(scope="module")
def rooms256_sor(rooms256_ref):
    labels, ref = rooms256_ref
    return labels, harmonic.solve(labels, method="sor"), ref


@pytest.fixture(scope="module")
def rects256_ref():
    labels = rects_map(256)
    return labels, reference_v(labels)


@pytest.fixture(scope="module")
def rects256(rects256_ref):
    labels, ref = rects256_ref
    return labels, harmonic.solve(labels), ref


@pytest.fixture(scope="module")
def rects256_sor(rects256_ref):
    labels, ref = rects256_ref
    return labels, harmonic.solve(labels, method="sor"), ref


# ---------------------------------------------------------------------------------------------------------------
# Large maps: agreement, descent, range.


@pytest.mark.parametrize("which", ["rooms256", "rects256", "rooms256_sor", "rects256_sor"])
def test_large_map_matches_direct_solve_and_descends(which, request):
    labels, field, ref = request.getfixturevalue(which)
    assert field.converged and field.method == ("sor" if which.endswith("_sor") else "multigrid")
    check_range(field)
    assert decades_error(field.v, ref) < 1e-6
    assert np.max(np.abs(field.phi - (1.0 - ref))) < 1e-7
    check_descent(labels, field.v)
    connected = goal_connected(labels)
    assert (field.v[connected] > 0).all()
    assert (field.v[labels == OBSTACLE] == 0).all() and (field.v[labels == GOAL] == 1).all()


def test_rooms_map_spans_dozens_of_decades(rooms256):
    labels, field, _ = rooms256
    decades = -np.log10(field.v[goal_connected(labels)].min())
    print(f"rooms 256: v spans {decades:.1f} decades, {field.cycles} cycles, {field.sweeps} sweeps")
    # phi = 1 - v rounds to exactly 1.0 on much of this map; v does not.
    assert decades > 30
    assert (field.phi[goal_connected(labels)] == 1.0).mean() > 0.3


def snake_map(rows: int, width: int) -> np.ndarray:
    """A one-cell-wide corridor folded ``rows`` times across a ``width``-cell map, with the goal at one end.

    Along a one-cell corridor ``v`` falls by a factor ``2 + sqrt(3)`` per cell (``4 v_i = v_(i-1) + v_(i+1)``), so
    the far end sits hundreds of decades below the goal.
    """
    labels = np.zeros((2 * rows - 1, width), dtype=np.int8)
    for k, r in enumerate(range(1, 2 * rows - 1, 2)):
        labels[r, :] = OBSTACLE
        labels[r, width - 1 if k % 2 == 0 else 0] = FREE  # the turn, at alternating ends
    labels[0, 0] = GOAL
    return labels


@pytest.mark.parametrize("method", METHODS)
def test_more_than_250_decades_match_direct_solve(method):
    labels = snake_map(12, 40)
    ref = reference_v(labels)
    connected = goal_connected(labels)
    assert -np.log10(ref[connected].min()) > 250
    field = harmonic.solve(labels, method=method)
    assert field.converged
    check_range(field)
    assert (field.v[connected] > 0).all()
    assert decades_error(field.v, ref) < 1e-6
    check_descent(labels, field.v)


@pytest.mark.parametrize("method", METHODS)
def test_a_field_that_reaches_the_1e300_floor_converges(method):
    # A straight one-cell corridor of 600 cells falls below 1e-300 after 525: beyond that v is flushed to 0. Cells
    # near the floor must neither stall the stopping test nor flip between 0 and ~1e-300.
    labels = np.zeros((1, 600), dtype=np.int8)
    labels[0, 0] = GOAL
    ref = reference_v(labels)
    field = harmonic.solve(labels, method=method)
    assert field.converged
    assert np.array_equal(field.v > 0, ref > 1e-300)
    # Only the last cells above the floor feel their flushed neighbours.
    assert decades_error(field.v, ref, floor=1e-290) < 1e-6


# ---------------------------------------------------------------------------------------------------------------
# Random small maps against the direct solve; maximum principle.

small_maps = st.integers(1, 20).flatmap(
    lambda ny: st.integers(1, 20).flatmap(
        lambda nx: arrays(np.int8, (ny, nx), elements=st.sampled_from([FREE, FREE, FREE, FREE, OBSTACLE, GOAL]))
    )
)

FIXED_MAPS = {
    "corridor": np.array([[0] * 12 + [2]], dtype=np.int8),
    "goal in wall": np.array([[1, 1, 1, 1], [1, 2, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0]], dtype=np.int8),
    "sealed room": np.array([[0, 0, 1, 0, 0], [2, 0, 1, 0, 0], [0, 0, 1, 0, 0]], dtype=np.int8),
    "rooms64": rooms_map(64),
    "rects64": rects_map(64),
}


def check_against_reference(labels: np.ndarray, method: str) -> harmonic.HarmonicField:
    field = harmonic.solve(labels, method=method)
    ref = reference_v(labels)
    assert field.method == method
    assert field.converged
    assert field.v.shape == labels.shape and field.v.dtype == np.float64 and field.phi.dtype == np.float64
    assert decades_error(field.v, ref) < 1e-6
    assert np.max(np.abs(field.phi - (1.0 - ref)), initial=0.0) < 1e-7
    assert (field.v[labels == FREE][ref[labels == FREE] == 0] == 0).all()
    return field


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", list(FIXED_MAPS))
def test_fixed_maps_match_direct_solve(name, method):
    labels = FIXED_MAPS[name]
    field = check_against_reference(labels, method)
    check_descent(labels, field.v)


@pytest.mark.parametrize("method", METHODS)
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(labels=small_maps)
def test_random_maps_match_direct_solve(labels, method):
    check_against_reference(labels, method)


@pytest.mark.parametrize("method", METHODS)
@settings(max_examples=100, deadline=None)
@given(labels=small_maps)
def test_maximum_principle(labels, method):
    field = harmonic.solve(labels, method=method)
    check_range(field)
    connected = goal_connected(labels)
    # A component bounded only by goals is identically 1 (to tolerance). Every other connected component also touches
    # a wall (the map border counts), so its values lie strictly between the obstacle value 0 and the goal value 1.
    comp, _ = ndi.label(labels == FREE)
    touches_wall = ndi.binary_dilation(np.pad(labels == OBSTACLE, 1, constant_values=True))[1:-1, 1:-1]
    walled = np.isin(comp, np.unique(comp[touches_wall & (labels == FREE)]))
    inner = connected & walled
    assert (field.v[inner] > 0).all() and (field.v[inner] < 1).all()
    assert (field.v[connected & ~walled] >= 1.0 - 1e-7).all()
    assert (field.v[(labels == FREE) & ~connected] == 0).all()
    assert (field.phi[(labels == FREE) & ~connected] == 1).all()


# ---------------------------------------------------------------------------------------------------------------
# Warm starts.


@pytest.mark.parametrize("change", ["goal moved 1 cell", "obstacle added"])
def test_multigrid_warm_start_is_as_accurate_as_cold_against_the_direct_solve(change, rooms256):
    # The benchmark's two changes on the office map: the warm field must meet the cold field's guarantees against an
    # independent direct solve (in log space, every goal-connected cell), in fewer cycles.
    labels, previous, _ = rooms256
    changed = move_goal(labels, 0, 1) if change == "goal moved 1 cell" else add_obstacle(labels)
    ref = reference_v(changed)
    cold = harmonic.solve(changed)
    warm = harmonic.solve(changed, init=previous)
    assert warm.converged and warm.warm and warm.local_cells > 0
    check_range(warm)
    assert decades_error(warm.v, ref) < 1e-6 and decades_error(cold.v, ref) < 1e-6
    assert np.array_equal(warm.v > 0, ref > 1e-300)
    assert warm.cycles < cold.cycles
    check_descent(changed, warm.v)


def test_local_sweeps_cover_the_goals_and_the_cells_that_changed():
    labels = rooms_map(128)
    previous = harmonic.solve(labels)
    moved = move_goal(labels, 0, 1)
    blocked = add_obstacle(labels)
    ny, nx = labels.shape
    for changed, seed, expect in (
        (labels, None, labels == GOAL),  # cold: the goals only
        (labels, previous.v, labels == GOAL),  # its own converged field: nothing changed
        (moved, previous.v, (moved == GOAL) | (labels == GOAL)),
        (blocked, previous.v, (labels == GOAL) | (blocked != labels)),
    ):
        v = np.zeros(harmonic_mg.padded_shape(ny, nx))
        active = np.zeros(v.shape, dtype=np.uint8)
        harmonic._setup(changed, v, active)
        source = np.zeros(v.shape, dtype=np.uint8)
        harmonic._mark_sources(changed, changed if seed is None else seed, active, seed is not None, source)
        assert np.array_equal(source[1 : ny + 1, 1 : nx + 1] > 0, expect)
    # The local cells: every active cell within the radius of a marked one, nothing else.
    v = np.zeros(harmonic_mg.padded_shape(ny, nx))
    active = np.zeros(v.shape, dtype=np.uint8)
    n_active = harmonic._setup(blocked, v, active)
    rows, cols = harmonic._local_cells(blocked, previous.v, active, n_active)
    marked = np.pad((labels == GOAL) | (blocked != labels), ((1, 1), (1, 1)))
    near = ndi.binary_dilation(marked, np.ones((3, 3), bool), iterations=harmonic_mg.LOCAL_RADIUS)
    got = np.zeros(v.shape, bool)
    got[rows, cols] = True
    assert np.array_equal(got, near[: v.shape[0], : v.shape[1]] & (active == 1))
    assert np.all(np.diff(rows * v.shape[1] + cols) > 0)  # row-major, no repeats


def test_unseeded_cells_take_a_nearest_seeded_value():
    labels = rooms_map(64)
    previous = harmonic.solve(labels)
    opened = labels.copy()
    opened[32:34, 0:30] = FREE  # most of a wall goes: its cells were 0 in the seed
    ny, nx = labels.shape
    for seed, expect_one in ((previous.v, False), (np.zeros(labels.shape), True)):
        v = np.zeros(harmonic_mg.padded_shape(ny, nx))
        v[1 : ny + 1, 1 : nx + 1] = seed
        active = np.zeros(v.shape, dtype=np.uint8)
        harmonic._setup(opened, v, active)
        seeded = (active == 1) & (v >= harmonic_mg.TINY)
        known = set(v[seeded].tolist())
        harmonic._fill_unseeded(v, active)
        filled = (active == 1) & ~seeded
        assert filled.any() and (v[active == 1] > 0).all() and (v <= 1).all()
        if expect_one:  # nothing seeded: every cell takes the goals' value, as a cold start would
            assert (v[filled] == 1.0).all()
        else:  # flat extension: each opened cell holds a value of the seed
            assert set(v[filled].tolist()) <= known
            assert (v[filled] < 0.05).all()  # the values beside the wall, far below a cold start's 1


def test_too_many_local_cells_fall_back_to_the_changed_ones_then_to_none():
    labels = rooms_map(128)
    crowded = labels.copy()
    crowded[(np.arange(128)[:, None] % 9 == 4) & (np.arange(128)[None, :] % 9 == 4) & (labels == FREE)] = GOAL
    previous = harmonic.solve(labels)
    cold = harmonic.solve(crowded)
    assert cold.converged and cold.local_cells == 0  # goals everywhere: no local sweeps
    blocked = crowded.copy()
    blocked[60:63, 100:103] = OBSTACLE
    warm = harmonic.solve(blocked, init=harmonic.solve(crowded))
    assert warm.converged and 0 < warm.local_cells <= (2 * harmonic_mg.LOCAL_RADIUS + 3) ** 2
    garbage = harmonic.solve(labels, init=np.random.default_rng(1).uniform(0.0, 1.0, labels.shape))
    assert garbage.converged and garbage.local_cells == 0  # every cell "changed": no local sweeps either
    assert decades_error(garbage.v, previous.v) < 1e-6


def test_a_far_change_is_solved_on_its_box_then_checked_on_every_cell():
    # An obstacle in the office's farthest room: the first warm cycle moves only that corner, so the next cycles run
    # on its box alone; the answer must still meet every guarantee against an independent direct solve, and the
    # full cycles (the first and the checking ones) must be fewer than a cold solve's.
    labels = rooms_map(192)
    previous = harmonic.solve(labels)
    changed = labels.copy()
    changed[176:179, 176:179] = OBSTACLE
    cold = harmonic.solve(changed)
    warm = harmonic.solve(changed, init=previous)
    ref = reference_v(changed)
    assert warm.converged and warm.box_cycles > 0
    assert 0 < warm.box_cells <= harmonic_mg.BOX_SHARE * int((cold.v > 0).sum())
    assert warm.cycles < cold.cycles // 2
    check_range(warm)
    assert decades_error(warm.v, ref) < 1e-6
    assert np.array_equal(warm.v > 0, ref > 1e-300)
    check_descent(changed, warm.v)
    # One budget bounds the full and the box cycles together.
    for budget in (1, 2, 3):
        short = harmonic.solve(changed, init=previous, max_cycles=budget)
        assert not short.converged and short.cycles + short.box_cycles == budget
        check_range(short)


@settings(max_examples=80, deadline=None)
@given(data=st.data())
def test_moved_box_holds_every_moved_cell_in_whole_blocks(data):
    # Against a numpy bounding box of the moved cells: the box holds it grown by the margin, stays in the interior,
    # has even sides, and is at most one cell larger per side than the grown, clipped box; NaN counts as moved.
    ny, nx = data.draw(st.integers(1, 24)), data.draw(st.integers(1, 24))
    shape = harmonic_mg.padded_shape(ny, nx)
    active = np.zeros(shape, dtype=np.uint8)
    active[1 : ny + 1, 1 : nx + 1] = data.draw(arrays(np.uint8, (ny, nx), elements=st.integers(0, 1)))
    before = data.draw(arrays(np.float64, shape, elements=st.floats(0.0, 1.0)))
    change = data.draw(arrays(np.float64, shape, elements=st.sampled_from([0.0, 0.0, 0.0, 1e-12, 1e-6, 0.5, np.nan])))
    v = before * (1.0 + change)
    moved, margin = 1e-8, data.draw(st.integers(0, 5))
    r0, r1, c0, c1 = harmonic_mg.moved_box(v, before, active, moved, margin)
    hit = (active == 1) & ~(np.abs(v - before) <= moved * v)
    if not hit.any():
        assert r1 < r0
        return
    ys, xs = np.nonzero(hit)
    for lo, hi, first, last, top in (
        (r0, r1, ys.min(), ys.max(), shape[0] - 2),
        (c0, c1, xs.min(), xs.max(), shape[1] - 2),
    ):
        want_lo, want_hi = max(first - margin, 1), min(last + margin, top)
        assert 1 <= lo <= want_lo and want_hi <= hi <= top
        assert (hi - lo + 1) % 2 == 0 and (hi - lo) - (want_hi - want_lo) <= 1


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(96, 160), data=st.data())
def test_a_warm_start_after_a_local_change_gives_the_direct_solution(n, data):
    # The planner's warm starts: the previous field of an office map, then a small rectangle of it relabelled (an
    # obstacle, a goal or free space appears) in the far rooms, where about a quarter of such changes leave the first
    # cycle's moved cells in a box small enough for box cycles: box and full cycles must give the direct solve.
    labels = rooms_map(n)
    previous = harmonic.solve(labels)
    y0, x0 = data.draw(st.integers(n - 24, n - 1)), data.draw(st.integers(n - 24, n - 1))
    h, w = data.draw(st.integers(1, 6)), data.draw(st.integers(1, 6))
    changed = labels.copy()
    changed[y0 : y0 + h, x0 : x0 + w] = data.draw(st.sampled_from([FREE, OBSTACLE, GOAL]))
    field = harmonic.solve(changed, init=previous)
    ref = reference_v(changed)
    assert field.converged
    check_range(field)
    assert decades_error(field.v, ref) < 1e-6
    assert np.array_equal(field.v > 0, ref > 1e-300)


finite_seeds = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(labels=small_maps, data=st.data())
def test_any_finite_seed_gives_the_direct_solution(labels, data):
    # Zeros, values above 1, negative, huge, subnormal or a previous field of other labels: a seed costs cycles at
    # most, never accuracy.
    seed = data.draw(arrays(np.float64, labels.shape, elements=finite_seeds))
    field = harmonic.solve(labels, init=seed)
    ref = reference_v(labels)
    assert field.converged and field.warm
    check_range(field)
    assert decades_error(field.v, ref) < 1e-6
    assert (field.v[labels == FREE][ref[labels == FREE] == 0] == 0).all()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_seed_is_refused_on_free_cells_only(bad):
    labels = rooms_map(64)
    seed = harmonic.solve(labels).v.copy()
    wall = tuple(np.argwhere(labels == OBSTACLE)[0])
    seed[wall] = bad  # a value on a wall is never read
    assert harmonic.solve(labels, init=seed).converged
    seed[tuple(np.argwhere(labels == FREE)[0])] = bad
    with pytest.raises(harmonic.HarmonicInputError, match="NaN or inf"):
        harmonic.solve(labels, init=seed)


@pytest.mark.parametrize("method", METHODS)
def test_warm_start_after_goal_moves_matches_cold(method, rooms256, rooms256_sor):
    labels, cold0, _ = rooms256 if method == "multigrid" else rooms256_sor
    moved = move_goal(labels, 2, 3)
    cold = harmonic.solve(moved, method=method)
    warm = harmonic.solve(moved, init=cold0, method=method)
    assert warm.converged and warm.warm and not cold.warm
    assert decades_error(warm.v, cold.v) < 1e-6
    assert warm.sweeps <= cold.sweeps
    check_descent(moved, warm.v)


def test_multigrid_warm_start_converges_in_the_far_field_of_a_large_office():
    # Regression: an unclipped K-cycle fit, dominated by the rows near the moved goal, all but froze the far rooms'
    # corrections; this warm solve then took 374 cycles against 23 cold.
    labels = rooms_map(512)
    moved = move_goal(labels, 0, 1)
    cold = harmonic.solve(moved)
    warm = harmonic.solve(moved, init=harmonic.solve(labels))
    assert warm.converged and warm.cycles <= cold.cycles
    assert decades_error(warm.v, cold.v) < 1e-6


@pytest.mark.parametrize("method", METHODS)
def test_warm_start_from_the_solution_is_nearly_free(method, rooms256, rooms256_sor):
    labels, cold, _ = rooms256 if method == "multigrid" else rooms256_sor
    again = harmonic.solve(labels, init=cold, method=method)
    assert again.converged and again.sweeps <= 2
    assert decades_error(again.v, cold.v) < 1e-7


def test_sor_warm_start_estimates_omega_for_the_new_labels(rooms256_sor):
    # The reported 2600-sweep warm office solve: the seed came from labels with many more goal cells, whose (much
    # smaller) omega was reused (2174 sweeps here against 534 cold). The omega must be the new labels' own, and the
    # warm solve, from a seed far from the answer, about as dear as a cold one.
    labels, cold, _ = rooms256_sor
    crowded = labels.copy()
    sub = crowded[::7, ::5]
    sub[sub == FREE] = GOAL
    stale = harmonic.solve(crowded, method="sor")
    assert stale.omega < cold.omega - 0.1
    warm = harmonic.solve(labels, init=stale, method="sor")
    assert warm.converged and warm.omega == cold.omega
    assert warm.sweeps < 1.2 * cold.sweeps
    assert decades_error(warm.v, cold.v) < 1e-6


@pytest.mark.parametrize("method", METHODS)
def test_warm_start_survives_label_changes(method):
    labels = rooms_map(64)
    old = harmonic.solve(labels, method=method)
    changed = labels.copy()
    changed[10:14, 10:14] = OBSTACLE  # an obstacle where v was large
    changed[40:44, 40:44] = GOAL  # a goal where v was small
    changed[33:36, :] = OBSTACLE  # seal the top half off from the goals
    changed[60:64, 0:4] = FREE  # and open cells that were obstacles (v = 0 in the seed)
    warm = harmonic.solve(changed, init=old.v, method=method)
    cold = harmonic.solve(changed, method=method)
    assert warm.converged
    assert decades_error(warm.v, cold.v) < 1e-6
    assert np.array_equal(warm.v == 0, cold.v == 0)
    assert (warm.v[changed == OBSTACLE] == 0).all() and (warm.v[changed == GOAL] == 1).all()
    check_descent(changed, warm.v)


@pytest.mark.parametrize("method", METHODS)
def test_warm_start_from_garbage_still_converges_to_the_answer(method):
    labels = rects_map(48)
    rng = np.random.default_rng(3)
    garbage = rng.uniform(-5.0, 5.0, labels.shape)
    warm = harmonic.solve(labels, init=garbage, method=method)
    assert warm.converged
    assert decades_error(warm.v, reference_v(labels)) < 1e-6


def test_nan_init_is_never_reported_converged():
    labels = rooms_map(64)
    poisoned = harmonic.solve(labels).v.copy()
    poisoned[20, 20] = np.nan
    with pytest.raises(harmonic.HarmonicInputError, match="NaN"):
        harmonic.solve(labels, init=poisoned)


def test_nan_in_the_iterate_fails_the_stopping_test():
    # The public API rejects non-finite seeds, so poison the kernels' state directly: their comparisons must not let
    # NaN through as "converged". The multigrid is poisoned twice: far from the goal (the global sweeps and the
    # coarse levels meet it) and beside it (the local sweeps meet it first).
    labels = rooms_map(128)
    for method, poison in (("sor", (60, 60)), ("multigrid", (60, 60)), ("multigrid", (10, 10))):
        v = np.zeros(harmonic_mg.padded_shape(128, 128))
        active = np.zeros(v.shape, dtype=np.uint8)
        n_active = harmonic._setup(labels, v, active)
        v[active == 1] = 0.5
        v[poison] = np.nan
        if method == "sor":
            sweeps, converged, worst = harmonic_sor.sor(v, active, 1.5, 1e-8, 50)
            assert not converged and sweeps == 50
        else:
            rows, cols = harmonic._local_cells(labels, None, active, n_active)
            hot = set(zip(rows.tolist(), cols.tolist(), strict=True))
            assert (poison in hot) == (poison == (10, 10))
            cycles, _, converged, worst, _, box_cycles = harmonic_mg.solve(v, active, 1e-8, 20, False, rows, cols)
            assert not converged and cycles + box_cycles == 20 and not worst <= 1e-8


@pytest.mark.parametrize(
    "init, match",
    [
        (np.zeros((4, 5)), "shape"),
        (np.full((4, 4), np.inf), "NaN or inf"),
        (np.full((4, 4), -np.inf), "NaN or inf"),
        (np.full((4, 4), "x"), "float array"),
        ("garbage", "float array"),
        (np.zeros(16), "shape"),
    ],
)
def test_bad_init_rejected(init, match):
    with pytest.raises(harmonic.HarmonicInputError, match=match):
        harmonic.solve(np.zeros((4, 4), np.int8), init=init)


def test_huge_and_negative_seeds_are_clipped():
    labels = rects_map(32)
    ref = reference_v(labels)
    for seed in (np.full(labels.shape, 1e300), np.full(labels.shape, -1e300), np.full(labels.shape, 5e-324)):
        field = harmonic.solve(labels, init=seed)
        assert field.converged and decades_error(field.v, ref) < 1e-6


# ---------------------------------------------------------------------------------------------------------------
# Edge cases and options.


def test_no_goals_gives_zero_v_and_converges():
    labels = rooms_map(64)
    labels[labels == GOAL] = FREE
    field = harmonic.solve(labels)
    assert field.converged and field.sweeps == 0
    assert (field.v == 0).all() and (field.phi == 1).all()


def test_no_free_cells():
    labels = np.array([[1, 2, 1], [2, 2, 1]], dtype=np.int8)
    field = harmonic.solve(labels)
    assert field.converged and field.sweeps == 0
    assert np.array_equal(field.v, (labels == GOAL).astype(float))
    assert np.array_equal(field.phi, (labels == OBSTACLE).astype(float))


@pytest.mark.parametrize("label, v", [(FREE, 0.0), (OBSTACLE, 0.0), (GOAL, 1.0)])
def test_one_by_one(label, v):
    field = harmonic.solve(np.full((1, 1), label, dtype=np.int8))
    assert field.converged and field.v.shape == (1, 1) and field.v[0, 0] == v and field.phi[0, 0] == 1.0 - v


def test_single_free_cell_beside_a_goal():
    field = harmonic.solve(np.array([[0, 2]], dtype=np.int8))
    assert field.converged and field.v[0, 0] == pytest.approx(0.25, rel=1e-12)


@pytest.mark.parametrize("bad", [np.zeros((3, 3), np.int64), np.zeros((3, 3), bool), np.zeros((3, 3), float)])
def test_non_int8_rejected(bad):
    with pytest.raises(harmonic.HarmonicInputError, match="int8"):
        harmonic.solve(bad)


def test_bad_labels_and_options_rejected():
    with pytest.raises(harmonic.HarmonicInputError, match="FREE"):
        harmonic.solve(np.full((2, 2), 3, np.int8))
    with pytest.raises(harmonic.HarmonicInputError, match="2-D"):
        harmonic.solve(np.zeros(4, np.int8))
    with pytest.raises(harmonic.HarmonicInputError, match="tol"):
        harmonic.solve(np.zeros((2, 2), np.int8), tol=0.0)
    grid = np.zeros((2, 2), np.int8)
    for options, match in [
        ({"method": "sor", "omega": 2.0}, "omega"),
        ({"method": "sor", "omega": float("nan")}, "omega"),
        ({"method": "sor", "omega": "1.5"}, "omega"),
        ({"omega": 1.5}, "sor' only"),
        ({"max_sweeps": 5}, "sor' only"),
        ({"method": "sor", "max_cycles": 5}, "multigrid' only"),
        ({"method": "jacobi"}, "method"),
        ({"tol": float("nan")}, "tol"),
        ({"tol": float("inf")}, "tol"),
        ({"tol": "1e-8"}, "tol"),
        ({"tol": True}, "tol"),
        ({"max_cycles": -1}, "max_cycles"),
        ({"max_cycles": 2.5}, "max_cycles"),
        ({"method": "sor", "max_sweeps": -1}, "max_sweeps"),
        ({"method": "sor", "max_sweeps": True}, "max_sweeps"),
    ]:
        with pytest.raises(harmonic.HarmonicInputError, match=match):
            harmonic.solve(grid, **options)


def test_input_errors_are_one_line_viewpoint_errors():
    with pytest.raises(ViewpointError) as info:
        harmonic.solve(np.zeros((3, 3), np.float32))
    assert "\n" not in str(info.value) and str(info.value).startswith("harmonic.solve:")


def test_budgets_report_not_converged():
    field = harmonic.solve(rooms_map(64), method="sor", max_sweeps=5)
    assert not field.converged and field.sweeps == 5 and field.cycles == 0
    check_range(field)
    field = harmonic.solve(rooms_map(64), max_cycles=3)
    assert not field.converged and field.cycles == 3 and field.sweeps == 5  # a cold first cycle has no pre-sweep
    check_range(field)


def test_explicit_omega_and_tolerance_are_used():
    labels = rooms_map(64)
    loose = harmonic.solve(labels, method="sor", tol=1e-4, omega=1.5)
    tight = harmonic.solve(labels, method="sor", tol=1e-12, omega=1.5)
    assert loose.omega == tight.omega == 1.5
    assert loose.sweeps < tight.sweeps and loose.max_update <= 1e-4 and tight.max_update <= 1e-12
    assert decades_error(tight.v, reference_v(labels)) < 1e-9
    loose = harmonic.solve(labels, tol=1e-4)
    tight = harmonic.solve(labels, tol=1e-12)
    assert loose.omega == tight.omega == 1.0 and loose.method == "multigrid"
    assert loose.cycles < tight.cycles and loose.max_update <= 1e-4 and tight.max_update <= 1e-12
    assert decades_error(tight.v, reference_v(labels)) < 1e-10


def test_result_is_frozen_and_read_only():
    field = harmonic.solve(rooms_map(40))
    with pytest.raises(AttributeError):
        field.sweeps = 0
    with pytest.raises(ValueError):
        field.v[0, 0] = 1.0


def test_numpy_scalar_options_are_accepted():
    labels = rooms_map(40)
    ref = reference_v(labels)
    for method, options in (
        ("multigrid", {"tol": np.float32(1e-9)}),
        ("sor", {"tol": np.float64(1e-9), "omega": np.float32(1.7)}),
    ):
        field = harmonic.solve(labels, method=method, **options)
        assert field.converged and decades_error(field.v, ref) < 1e-6


def test_deterministic():
    labels = rects_map(64)
    assert np.array_equal(harmonic.solve(labels).v, harmonic.solve(labels).v)


def test_warmup_compiles_what_a_real_solve_uses():
    """After ``warmup`` on its tiny grid, cold and warm solves of a walled room with both methods compile nothing
    more."""
    warm, new = signatures_beyond_warmup("from core import harmonic\nharmonic.warmup()", """
import numpy as np
from core.grid import GOAL, OBSTACLE
from core.harmonic import LABEL_DTYPE, METHODS, solve
labels = np.zeros((96, 130), dtype=LABEL_DTYPE)
labels[:, 0] = labels[:, -1] = labels[0] = labels[-1] = OBSTACLE
labels[30:60, 50:55] = OBSTACLE
labels[80, 100] = GOAL
for method in METHODS:
    solve(labels, init=solve(labels, method=method), method=method)
""")
    assert warm > 0 and new == {}
